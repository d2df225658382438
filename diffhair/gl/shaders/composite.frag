#version 330 core
// Composite (paper 3.5): cel-shaded body or hair tones (the diffuse pass, deferred), highlight
// strips on the hair, outlines (the Sobel pass) on top; straight RGBA. The diffuse and outline
// passes run here, per pixel, rather than into targets of their own: the frame then writes and
// reads two full-size targets fewer.
#include "common.glsl"
#include "reference_buffer.glsl"
#include "outline.glsl"
#include "tones.glsl"
uniform usampler2D reference;
uniform sampler2D edges;
uniform sampler2D ramp;
uniform sampler2D highlight;
uniform float threshold;
uniform float softness;
uniform vec3 spec_color;
uniform vec3 outline_color;
uniform bvec3 passes;  // diffuse, highlight, outline
out vec4 composite;

void main() {
    ivec2 q = ivec2(gl_FragCoord.xy) + PAD;  // this pixel in the padded reference buffer
    // One texel holds what the pixel shows: hair (coverage 1: the GL reference pass is hard) or
    // the visible body, and the N.L of whichever it is (the body pass leaves the head's there).
    Reference r = unpack_reference(texelFetch(reference, q, 0));
    float cov = r.coverage, body = r.body;
    bool hair = cov > 0.0;
    // Without the diffuse pass the hair is flat.
    vec3 rgb = toon_tone(ramp, hair && !passes.x ? 1.0 : r.ndotl, hair ? HAIR_RAMP : SKIN_RAMP) * (cov + body);
    float a = cov + body;
    float hl = passes.y ? texelFetch(highlight, ivec2(gl_FragCoord.xy), 0).r * cov : 0.0;
    float k = passes.z ? outline_ink(edges, q, threshold, softness) : 0.0;
    rgb = spec_color * hl + rgb * (1.0 - hl);   a = hl + a * (1.0 - hl);
    rgb = outline_color * k + rgb * (1.0 - k);  a = k + a * (1.0 - k);
    composite = vec4(rgb / max(a, 1e-6), a);
}
