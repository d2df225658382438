#version 330 core
// The zigzag highlight along a strip (diffhair.render.highlight.zigzag_alpha, the same formula):
// a band on the root side with TEETH_PER_LINK triangular teeth per link on the tip side, tapered
// to points at the strip's two ends. The teeth run per link, so a strip of any number of links
// is neither stretched nor squashed. Hidden where hair nearer than the strip covers the pixel.
// Blended as 1 - prod(1 - alpha).
#include "common.glsl"
#include "reference_buffer.glsl"
uniform usampler2D reference;
uniform float aa_px;
uniform float ztol;
in vec2 pixel;
flat in vec2 v_a;
flat in vec2 v_b;
flat in vec2 v_n;
flat in vec4 v_strip;
flat in vec2 v_shade;
out float alpha;

void main() {
    vec2 q = fragment_pixel();
    vec2 d = v_b - v_a;
    float len2 = max(dot(d, d), 1e-6);
    float len = sqrt(len2);
    vec2 r = q - v_a;
    float u = dot(r, d) / len2;
    float v = dot(r, v_n);
    float hw = v_strip.x, zig = v_strip.y, rank = v_strip.z, links = v_strip.w;
    float s = (rank + clamp(u, 0.0, 1.0)) / links;  // position along the whole strip, 0..1
    float thick = hw * sqrt(clamp(4.0 * s * (1.0 - s), 0.0, 1.0) + 1e-6);
    float phase = u * TEETH_PER_LINK;
    float tooth = 1.0 - abs(2.0 * (phase - floor(phase)) - 1.0);
    float band = smoothstep01((v + thick) / aa_px + 0.5) * smoothstep01((thick * (1.0 + zig * tooth) - v) / aa_px + 0.5);
    float ends = smoothstep01((u * len + STRIP_END_PX) / aa_px + 0.5) * smoothstep01(((1.0 - u) * len + STRIP_END_PX) / aa_px + 0.5);
    Reference hair = unpack_reference(texelFetch(reference, ivec2(gl_FragCoord.xy) + PAD, 0));
    float zhair = hair.coverage > COVERAGE_CUT ? hair.depth : FAR;
    float visible = zhair + ztol > v_shade.y ? 1.0 : 0.0;
    alpha = v_shade.x * band * ends * visible;
}
