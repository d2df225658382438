#version 330 core
// Reference pass: one instance per hair particle, nearest in drawing order first; its billboard
// is expanded here from the particle's centre and width (a screen-aligned square around the
// round splat). Nothing is interpolated: the fragment needs only the centre and the radius.
#include "common.glsl"
uniform vec3 head_center;
uniform float head_radius;
uniform bool body_shown;
uniform vec3 head_px;  // the head's footprint: projected centre and reach, pixels
uniform bool cull;  // false: test every fragment against the body (the slow reference)
in vec2 corner;         // per vertex: (-1, -1) .. (1, 1)
in vec3 position;       // per instance
in float width;         // billboard diameter, world units
in vec4 faded_id;       // strand identity times the root fade g(t)
in float ndotl;
flat out vec3 v_disc;   // centre (pixels), radius squared
flat out vec4 v_id;
flat out float v_ndotl;
flat out float v_depth;
flat out int v_behind;  // could the head be in front of this particle somewhere on its square?

void main() {
    vec3 pc = to_camera(position);
    float z = max(pc.z, 1e-6);
    float scale = sqrt(focal.x * focal.y);
    vec2 centre = pc.xy / z * focal + principal;
    float radius = max(0.5 * width * scale / z, 1e-3);
    v_disc = vec3(centre, radius * radius);
    v_id = faded_id;
    v_ndotl = ndotl;
    v_depth = pc.z;
    // The head is in front of nothing nearer than its nearest point, nor outside its footprint.
    vec3 hc = to_camera(head_center);
    float near = hc.z - head_radius;
    float off = length(centre - head_px.xy);
    v_behind = (!cull || (body_shown && pc.z > near && off < head_px.z + 1.5 * radius + 1.0)) ? 1 : 0;
    // Wholly hidden: behind the head's centre plane and inside the projection of the head's
    // disc in that plane (the ray meets the sphere before the disc) -- no fragment to shade.
    bool hidden = cull && body_shown && near > 1e-3 && pc.z >= hc.z && off + 1.5 * radius + 1.0 < min(focal.x, focal.y) * head_radius / hc.z;
    gl_Position = pc.z > 1e-3 && !hidden ? pixel_to_clip(centre + corner * (radius + 0.01)) : vec4(2.0, 2.0, 2.0, 1.0);
}
