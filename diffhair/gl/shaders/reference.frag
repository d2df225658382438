#version 330 core
// A hard segment splat (diffhair.render.splat.capsule_alpha at its hard settings): the pixels
// within r(u) of the point u of the segment nearest them; N.L interpolated along the axis (and
// extrapolated over the caps), so tone boundaries are smooth curves. Hidden where the body is in
// front of the particle (the paper's fragment depth test). Splats come nearest-in-drawing-order
// first and a depth test keeps the first one drawn at each pixel: the painter's result, with
// hidden fragments rejected before they are shaded.
#include "common.glsl"
#include "reference_buffer.glsl"
uniform sampler2D body;  // (coverage, depth, N.L, 0)
flat in vec4 v_segment;
flat in vec2 v_radius;
flat in vec2 v_ndotl;
flat in float v_depth;
flat in uint v_id;
flat in int v_behind;
out uvec4 reference;

void main() {
    vec2 p = fragment_pixel() - v_segment.xy;
    vec2 d = v_segment.zw;
    float len2 = dot(d, d);
    float t = len2 > 1e-4 ? dot(p, d) / len2 : 0.0;
    float u = clamp(t, 0.0, 1.0);
    vec2 q = p - u * d;
    float r = v_radius.x + u * v_radius.y;
    if (dot(q, q) > r * r) discard;
    if (v_behind != 0) {
        vec4 b = texelFetch(body, ivec2(gl_FragCoord.xy), 0);
        if (b.x > COVERAGE_CUT && v_depth > b.y) discard;
    }
    float ndotl = v_ndotl.x + clamp(t, -EXTRAPOLATE, 1.0 + EXTRAPOLATE) * v_ndotl.y;
    reference = pack_reference(v_id, ndotl, v_depth, 1.0, 0.0);
}
