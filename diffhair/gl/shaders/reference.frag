#version 330 core
// Hard segment splats (diffhair.render.splat.capsule_alpha at its hard settings), the run's in
// drawing order: the first whose pixels within r(u) of the point u of its segment nearest them
// hold this pixel, and that the body is not in front of (the paper's fragment depth test),
// writes it; N.L interpolated along the axis (and extrapolated over the caps), so tone
// boundaries are smooth curves. Runs come nearest-in-drawing-order first and a depth test keeps
// the first one drawn at each pixel: the painter's result, with hidden fragments rejected
// before they are shaded.
#include "common.glsl"
#include "reference_buffer.glsl"
#include "head.glsl"
flat in vec4 v_segment[RUN];
flat in vec3 v_radius[RUN];
flat in vec2 v_ndotl[RUN];
flat in float v_depth[RUN];
flat in uint v_id[RUN];
flat in int v_state[RUN];
flat in int v_count;
out uvec4 reference;

void main() {
    vec2 f = fragment_pixel();
    // Which of the run's splats hold this pixel (most pixels of the quad: none, or only splats
    // the depth test has already rejected the fragment for); the first the body does not hide
    // is drawn.
    uint covered = 0u;
    float ts[RUN];
    for (int j = 0; j < RUN; ++j) {
        ts[j] = 0.0;
        if (j >= v_count || v_state[j] == 0) continue;
        vec2 p = f - v_segment[j].xy;
        vec2 d = v_segment[j].zw;
        float t = dot(p, d) * v_radius[j].z;
        float u = clamp(t, 0.0, 1.0);
        vec2 q = p - u * d;
        float r = v_radius[j].x + u * v_radius[j].y;
        ts[j] = t;
        covered |= dot(q, q) > r * r ? 0u : 1u << j;
    }
    if (covered == 0u) discard;
    bool test_body = false;
    for (int j = 0; j < RUN; ++j) test_body = test_body || (((covered >> j) & 1u) != 0u && v_state[j] == 2);
    Head head = test_body ? cast_head(f) : Head(0.0, 0.0, vec3(0.0));
    int hit = -1;
    for (int j = RUN - 1; j >= 0; --j) {
        bool hidden = v_state[j] == 2 && head.coverage > COVERAGE_CUT && v_depth[j] > head.depth;
        hit = ((covered >> j) & 1u) != 0u && !hidden ? j : hit;
    }
    if (hit < 0) discard;
    float ndotl = v_ndotl[hit].x + clamp(ts[hit], -EXTRAPOLATE, 1.0 + EXTRAPOLATE) * v_ndotl[hit].y;
    reference = pack_reference(v_id[hit], ndotl, v_depth[hit], 1.0, 0.0);
}
