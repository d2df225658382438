#version 330 core
// Reference pass: one instance per segment splat (a particle to the next along its strand,
// diffhair.render.splat), nearest in drawing order first; its quad is expanded here around the
// round-capped segment in screen space. Nothing is interpolated: the fragment needs only the
// segment, its radii and the values at its ends.
#include "common.glsl"
#include "reference_buffer.glsl"
uniform vec3 head_center;
uniform float head_radius;
uniform bool body_shown;
uniform vec3 head_px;  // the head's footprint: projected centre and reach, pixels
uniform bool cull;  // false: test every fragment against the body (the slow reference)
in vec2 corner;         // per vertex: (-1, -1) .. (1, 1)
in vec3 start;          // per instance: the particle
in vec3 end;            // the next particle along the strand (the particle itself at a tip)
in vec2 widths;         // billboard diameters at both ends, world units
in vec2 ndotl;          // N.L at both ends
in float fade;          // the root fade g(t) of the particle
in float strand;        // the strand's index
flat out vec4 v_segment;  // start and axis, pixels
flat out vec2 v_radius;   // radius at the start and its change along the axis
flat out vec2 v_ndotl;    // N.L at the start and its change along the axis
flat out float v_depth;
flat out uint v_id;
flat out int v_behind;    // could the head be in front of this splat somewhere on its quad?

vec3 project(vec3 p_camera, float width) {
    float z = max(p_camera.z, 1e-6);
    return vec3(p_camera.xy / z * focal + principal, max(0.5 * width * sqrt(focal.x * focal.y) / z, MIN_RADIUS_PX));
}

void main() {
    vec3 pa = to_camera(start), pb = to_camera(end);
    vec3 a = project(pa, widths.x), b = project(pb, widths.y);
    vec2 d = b.xy - a.xy;
    v_segment = vec4(a.xy, d);
    v_radius = vec2(a.z, b.z - a.z);
    v_ndotl = vec2(ndotl.x, ndotl.y - ndotl.x);
    v_depth = pa.z;
    v_id = pack_strand(strand, fade);
    float r = max(a.z, b.z) + FOOTPRINT_SLACK_PX;
    // The head is in front of nothing nearer than its nearest point, nor outside its footprint.
    vec3 hc = to_camera(head_center);
    float near = hc.z - head_radius;
    float off = min(length(a.xy - head_px.xy), length(b.xy - head_px.xy));
    float far_off = max(length(a.xy - head_px.xy), length(b.xy - head_px.xy));
    v_behind = (!cull || (body_shown && pa.z > near && off < head_px.z + 1.5 * r + 1.0)) ? 1 : 0;
    // Wholly hidden: behind the head's centre plane and inside the projection of the head's
    // disc in that plane (the ray meets the sphere before the disc) -- no fragment to shade.
    bool hidden = cull && body_shown && near > NEAR && pa.z >= hc.z && pb.z >= hc.z
                  && far_off + 1.5 * r + 1.0 < min(focal.x, focal.y) * head_radius / hc.z;
    float len = length(d);
    vec2 along = len > 1e-6 ? d / len : vec2(1.0, 0.0);
    vec2 across = vec2(-along.y, along.x);
    vec2 p = mix(a.xy - along * r, b.xy + along * r, 0.5 * corner.x + 0.5) + across * (r * corner.y);
    gl_Position = pa.z > NEAR && pb.z > NEAR && !hidden ? pixel_to_clip(p) : vec4(2.0, 2.0, 2.0, 1.0);
}
