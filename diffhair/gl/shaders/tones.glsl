// Toon ramps (paper 3.4.1): a 1D texture over N.L in [-1, 1] in two rows, the hair's and the
// skin's (sampled at their texel centres).
vec3 hair_tone(sampler2D ramp, float ndotl) {
    return texture(ramp, vec2(0.5 * ndotl + 0.5, (0.0 + 0.5) / 2.0)).rgb;
}

vec3 skin_tone(sampler2D ramp, float ndotl) {
    return texture(ramp, vec2(0.5 * ndotl + 0.5, (1.0 + 0.5) / 2.0)).rgb;
}
