#version 330 core
// The zigzag texture along a strip: layer k of the array has the teeth of a strip of k + 1
// links, so a strip of any length is neither stretched nor squashed. Hidden where hair nearer
// than the strip covers the pixel. Blended as 1 - prod(1 - alpha).
#include "common.glsl"
#include "reference_buffer.glsl"
uniform sampler2DArray zigzag;  // x: position along the whole strip, y: across in half widths
uniform usampler2D reference;
uniform float id_range;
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
    float s = (rank + clamp(u, 0.0, 1.0)) / links;
    float layers = float(textureSize(zigzag, 0).z);
    float layer = min(links, layers) - 1.0;
    float y = (v / hw + 1.0) / (2.0 + zig);
    float band = (y < 0.0 || y > 1.0) ? 0.0 : texture(zigzag, vec3(s, y, layer)).r;
    float ends = smoothstep01((u * len + 0.5) / aa_px + 0.5) * smoothstep01(((1.0 - u) * len + 0.5) / aa_px + 0.5);
    Reference hair = unpack_reference(texelFetch(reference, ivec2(gl_FragCoord.xy) + PAD, 0), id_range);
    float zhair = hair.coverage > 0.5 ? hair.depth : 1.0e6;
    float visible = zhair + ztol > v_shade.y ? 1.0 : 0.0;
    alpha = v_shade.x * band * ends * visible;
}
