#version 330 core
// The outline layer on its own (read back on request; the composite computes the same ink).
#include "common.glsl"
#include "reference_buffer.glsl"
#include "outline.glsl"
uniform sampler2D edges;
uniform float threshold;
uniform float softness;
out float ink;

void main() {
    ink = outline_ink(edges, ivec2(gl_FragCoord.xy) + PAD, threshold, softness);
}
