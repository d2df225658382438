// Toon ramps (paper 3.4.1): a 1D texture over N.L in [-1, 1]; row 0 the hair, row 1 the skin.
vec3 hair_tone(sampler2D ramp, float ndotl) {
    return texture(ramp, vec2(0.5 * ndotl + 0.5, 0.25)).rgb;
}

vec3 skin_tone(sampler2D ramp, float ndotl) {
    return texture(ramp, vec2(0.5 * ndotl + 0.5, 0.75)).rgb;
}
