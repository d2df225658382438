#version 330 core
// The diffuse layer on its own (read back on request; the composite computes the same tones),
// zero where there is no hair:
// the toon ramp applied per pixel to the N.L the reference pass left there (deferred, so tone
// regions have clean boundaries, not the paper's figure-10 bands).
#include "common.glsl"
#include "reference_buffer.glsl"
#include "tones.glsl"
uniform usampler2D reference;
uniform sampler2D ramp;
out vec4 diffuse;

void main() {
    Reference r = unpack_reference(texelFetch(reference, ivec2(gl_FragCoord.xy) + PAD, 0));
    diffuse = vec4(hair_tone(ramp, r.ndotl) * r.coverage, r.coverage);
}
