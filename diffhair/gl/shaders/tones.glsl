// Toon ramps (paper 3.4.1): a 1D texture over N.L in [-1, 1] in two rows, the hair's and the
// skin's (sampled at their texel centres).
const int HAIR_RAMP = 0;
const int SKIN_RAMP = 1;

vec3 toon_tone(sampler2D ramp, float ndotl, int row) {
    return texture(ramp, vec2(0.5 * ndotl + 0.5, (float(row) + 0.5) / 2.0)).rgb;
}

vec3 hair_tone(sampler2D ramp, float ndotl) {
    return toon_tone(ramp, ndotl, HAIR_RAMP);
}
