#version 330 core
// Highlight strips (paper 3.4.2): one instance per link between merged specular points (or a
// lone point), a quad from a to b in pixels, across from the root side (-hw) to the tip side
// of the zigzag teeth (hw (1 + zig)), with an anti-aliasing margin.
#include "common.glsl"
uniform float aa_px;
in vec2 corner;   // per vertex: (0, 0) .. (1, 1)
in vec2 a;        // per instance, pixels
in vec2 b;
in vec2 n;        // unit, across the strip towards the tips
in float hw;      // half width, pixels
in float zig;
in float rank;    // links before this one in its strip
in float links;   // links in the strip
in float strength;
in float depth;
out vec2 pixel;
flat out vec2 v_a;
flat out vec2 v_b;
flat out vec2 v_n;
flat out vec4 v_strip;  // hw, zig, rank, links
flat out vec2 v_shade;  // strength, depth

void main() {
    vec2 d = b - a;
    float len = length(d);
    vec2 along = len > 1e-6 ? d / len : vec2(-n.y, n.x);
    float m = STRIP_END_PX + 2.0 * aa_px;
    vec2 p0 = a - along * m, p1 = b + along * m;
    float lo = -hw - m, hi = hw * (1.0 + zig) + m;
    pixel = mix(p0, p1, corner.x) + n * mix(lo, hi, corner.y);
    v_a = a; v_b = b; v_n = n;
    v_strip = vec4(hw, zig, rank, links);
    v_shade = vec2(strength, depth);
    gl_Position = pixel_to_clip(pixel);
}
