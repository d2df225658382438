// The reference buffer (paper 3.2), one RGBA32UI texel a pixel, so the outline's Sobel reads one
// texel per neighbour:
//   x  the strand identity faded by g(t), 4 signed bytes scaled by id_range
//   y  N.L (float bits)        z  camera depth (float bits)
//   w  hair coverage (low 16 bits) and visible body coverage (high 16 bits), unorm
// A cleared texel (all zero) reads as "nothing here". The body and reference targets have a ring
// of PAD pixels round the image (drawn like the rest), so a pass over the image reads the
// texel of its pixel p at p + PAD, and its neighbours without a bounds test.
const int PAD = 1;
struct Reference {
    vec4 ids;
    float ndotl;
    float depth;
    float coverage;
    float body;
};

uint pack_ids(vec4 ids, float id_range) {
    ivec4 b = ivec4(round(clamp(ids / id_range, -1.0, 1.0) * 127.0)) & 0xff;
    return uint(b.x | (b.y << 8) | (b.z << 16) | (b.w << 24));
}

vec4 unpack_ids(uint x, float id_range) {
    int v = int(x);
    ivec4 b = ivec4(v << 24, v << 16, v << 8, v) >> 24;  // arithmetic shifts sign-extend the bytes
    return vec4(b) * (id_range / 127.0);
}

uvec4 pack_reference(vec4 ids, float id_range, float ndotl, float depth, float coverage, float body) {
    uvec2 c = uvec2(round(clamp(vec2(coverage, body), 0.0, 1.0) * 65535.0));
    return uvec4(pack_ids(ids, id_range), floatBitsToUint(ndotl), floatBitsToUint(depth), c.x | (c.y << 16));
}

vec2 unpack_coverage(uint w) {
    return vec2(uvec2(w & 0xffffu, w >> 16)) / 65535.0;
}

Reference unpack_reference(uvec4 t, float id_range) {
    vec2 c = unpack_coverage(t.w);
    return Reference(unpack_ids(t.x, id_range), uintBitsToFloat(t.y), uintBitsToFloat(t.z), c.x, c.y);
}
