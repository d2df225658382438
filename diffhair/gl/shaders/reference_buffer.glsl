// The reference buffer (paper 3.2), one RGBA32UI texel a pixel, all that a pixel shows:
//   x  the topmost strand: its index + 1 (low 16 bits; 0 = none) and its root fade g(t)
//      (high 16 bits, unorm)
//   y  N.L of the hair, or of the body where no hair is (float bits)
//   z  camera depth of the hair (float bits)
//   w  hair coverage (low 16 bits) and visible body coverage (high 16 bits), unorm
// A cleared texel (all zero) reads as "nothing here". From it the edge pass makes an RGBA8 "edge"
// texel, what the outline's Sobel reads of each neighbour (llvmpipe fetches 8-bit texels about
// twice as fast as 32-bit integer ones):
//   r, g  the topmost strand's index + 1 (low and high byte; 0 = none: hair coverage is 1 where
//         there is a strand, the GL reference pass being hard)
//   b     its root fade                a  visible body coverage
// The body, reference and edge targets have a ring of PAD pixels round the image (drawn like the
// rest), so a pass over the image reads the texel of its pixel p at p + PAD, and its neighbours
// without a bounds test.
const int PAD = 1;
struct Reference {
    int strand;
    float fade;
    float ndotl;
    float depth;
    float coverage;
    float body;
};

uint pack_strand(float strand, float fade) {
    return uint(strand + 1.0) | (uint(round(clamp(fade, 0.0, 1.0) * 65535.0)) << 16);
}

int unpack_strand(uint x) {
    return int(x & 0xffffu) - 1;
}

float unpack_fade(uint x) {
    return float(x >> 16) / 65535.0;
}

uvec4 pack_reference(uint id, float ndotl, float depth, float coverage, float body) {
    uvec2 c = uvec2(round(clamp(vec2(coverage, body), 0.0, 1.0) * 65535.0));
    return uvec4(id, floatBitsToUint(ndotl), floatBitsToUint(depth), c.x | (c.y << 16));
}

vec2 unpack_coverage(uint w) {
    return vec2(uvec2(w & 0xffffu, w >> 16)) / 65535.0;
}

Reference unpack_reference(uvec4 t) {
    vec2 c = unpack_coverage(t.w);
    return Reference(unpack_strand(t.x), unpack_fade(t.x), uintBitsToFloat(t.y), uintBitsToFloat(t.z), c.x, c.y);
}

vec4 pack_edge(uint id, float body) {
    uint s = id & 0xffffu;
    return vec4(float(s & 0xffu), float(s >> 8), round(unpack_fade(id) * 255.0), round(clamp(body, 0.0, 1.0) * 255.0)) / 255.0;
}

// An edge texel's strand (-1 for none), its root fade times the hair coverage, and the hair and
// visible body coverages.
struct Edge {
    int strand;
    float faded;
    vec2 coverage;
};

Edge unpack_edge(vec4 e) {
    ivec4 b = ivec4(round(e * 255.0));
    int s = b.x + (b.y << 8) - 1;
    float hair = s >= 0 ? 1.0 : 0.0;
    return Edge(s, e.z * hair, vec2(hair, e.w));
}
