#version 330 core
// Edge pass: what the outline's Sobel reads of each pixel, from its reference texel into an
// RGBA8 edge texel (reference_buffer.glsl), over the content rectangle and its ring of PAD
// pixels: the Sobel then fetches eight 8-bit texels a pixel rather than eight 32-bit ones.
#include "common.glsl"
#include "reference_buffer.glsl"
uniform usampler2D reference;
out vec4 edge;

void main() {
    uvec4 t = texelFetch(reference, ivec2(gl_FragCoord.xy), 0);
    edge = pack_edge(t.x, unpack_coverage(t.w).y);
}
