#version 330 core
// Reference pass: one instance per *run* of up to RUN segment splats (a particle to the next
// along its strand, diffhair.render.splat) that come one after another in the drawing order,
// nearest first. Consecutive splats of a strand overlap by their caps, so one quad round the
// run (an oriented box round its discs) rasterizes far fewer fragments than a quad a splat;
// the fragment tests the run's splats in drawing order and keeps the first that covers it,
// which is what drawing them one by one behind the depth test gives. Nothing is interpolated.
#include "common.glsl"
#include "reference_buffer.glsl"
uniform vec3 head_center;
uniform float head_radius;
uniform bool body_shown;
uniform vec3 head_px;  // the head's footprint: projected centre and reach, pixels
uniform float body_near;  // the camera depth of the neck and shoulders' nearest point (FAR: none)
uniform bool cull;  // false: test every fragment against the body (the slow reference)
in vec2 corner;         // per vertex: (-1, -1) .. (1, 1)
in vec4 point0;         // per instance: the run's particles along the strand (position and
in vec4 point1;         // billboard diameter, world units): splat j runs from point j to j + 1
in vec4 point2;         // (from j + 1 to j when the run is reversed)
in vec4 point3;
in vec4 point4;
in vec4 ndotl_a;        // N.L at points 0-3
in float ndotl_b;       // N.L at point 4
in vec4 fades;          // the root fade g(t) of each splat's particle
in vec3 run;            // the strand's index, the splats in the run, reversed (0 or 1)
// Per splat of the run, flat: 12 components, 49 with v_count for RUN = 4 (GL 3.3 guarantees 60).
flat out vec4 v_segment[RUN];  // start and axis, pixels
flat out vec3 v_radius[RUN];   // radius at the start, its change along the axis, 1 / |axis|^2 (0: no axis)
flat out vec2 v_ndotl[RUN];    // N.L at the start and its change along the axis
flat out float v_depth[RUN];
flat out uint v_id[RUN];
flat out int v_state[RUN];     // 0: not drawn; 1: drawn; 2: drawn, the head may be in front
flat out int v_count;

vec3 project(vec3 p_camera, float width) {
    float z = max(p_camera.z, 1e-6);
    return vec3(p_camera.xy / z * focal + principal, max(0.5 * width * sqrt(focal.x * focal.y) / z, MIN_RADIUS_PX));
}

void main() {
    vec4 points[5] = vec4[5](point0, point1, point2, point3, point4);
    float nl[5] = float[5](ndotl_a.x, ndotl_a.y, ndotl_a.z, ndotl_a.w, ndotl_b);
    int count = int(run.y);
    int rev = int(run.z);
    v_count = count;
    vec3 hc = to_camera(head_center);
    float near = hc.z - head_radius;
#if BODY_CAPSULES > 0
    near = min(near, body_near);
#endif
    // The box's axis: from the run's first point to its last on screen.
    vec3 first = to_camera(points[0].xyz), last = to_camera(points[count].xyz);
    vec2 chord = project(last, 0.0).xy - project(first, 0.0).xy;
    float len = length(chord);
    vec2 along = len > 1e-6 ? chord / len : vec2(1.0, 0.0);
    vec2 across = vec2(-along.y, along.x);
    vec2 lo = vec2(1e30), hi = vec2(-1e30);
    bool any = false;
    for (int j = 0; j < RUN; ++j) {
        v_state[j] = 0;
        if (j >= count) continue;
        int ia = j + rev, ib = j + 1 - rev;
        vec3 pa = to_camera(points[ia].xyz), pb = to_camera(points[ib].xyz);
        vec3 a = project(pa, points[ia].w), b = project(pb, points[ib].w);
        vec2 d = b.xy - a.xy;
        v_segment[j] = vec4(a.xy, d);
        float len2 = dot(d, d);
        v_radius[j] = vec3(a.z, b.z - a.z, len2 > 1e-4 ? 1.0 / len2 : 0.0);
        v_ndotl[j] = vec2(nl[ia], nl[ib] - nl[ia]);
        v_depth[j] = pa.z;
        v_id[j] = pack_strand(run.x, fades[j]);
        float r = max(a.z, b.z) + FOOTPRINT_SLACK_PX;
        // The body is in front of nothing nearer than its nearest point, nor outside its footprint.
        float off = min(length(a.xy - head_px.xy), length(b.xy - head_px.xy));
        float far_off = max(length(a.xy - head_px.xy), length(b.xy - head_px.xy));
        bool behind = !cull || (body_shown && pa.z > near && off < head_px.z + 1.5 * r + 1.0);
        // Wholly hidden: behind the head's centre plane and inside the projection of the head's
        // disc in that plane (the ray meets the sphere before the disc) -- no fragment to shade.
        bool hidden = cull && body_shown && near > NEAR && pa.z >= hc.z && pb.z >= hc.z
                      && far_off + 1.5 * r + 1.0 < min(focal.x, focal.y) * head_radius / hc.z;
        if (pa.z > NEAR && pb.z > NEAR && !hidden) {
            v_state[j] = behind ? 2 : 1;
            vec2 ua = vec2(dot(a.xy, along), dot(a.xy, across)), ub = vec2(dot(b.xy, along), dot(b.xy, across));
            lo = min(lo, min(ua, ub) - r);
            hi = max(hi, max(ua, ub) + r);
            any = true;
        }
    }
    vec2 c = mix(lo, hi, 0.5 * corner + 0.5);
    gl_Position = any ? pixel_to_clip(along * c.x + across * c.y) : vec4(2.0, 2.0, 2.0, 1.0);
}
