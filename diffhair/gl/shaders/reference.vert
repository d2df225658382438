#version 330 core
// Reference pass: one instance per hair particle, in drawing order; its billboard is expanded
// here from the particle's centre and width (a screen-aligned square around the round splat).
#include "common.glsl"
in vec2 corner;         // per vertex: (-1, -1) .. (1, 1)
in vec3 position;       // per instance
in float width;         // billboard diameter, world units
in vec4 faded_id;       // strand identity times the root fade g(t)
in float ndotl;
out vec2 centre;
out float radius;
flat out vec4 v_id;
flat out float v_ndotl;
flat out float v_depth;

void main() {
    vec3 pc = to_camera(position);
    float z = max(pc.z, 1e-6);
    centre = pc.xy / z * focal + principal;
    radius = max(0.5 * width * sqrt(focal.x * focal.y) / z, 1e-3);
    v_id = faded_id;
    v_ndotl = ndotl;
    v_depth = pc.z;
    gl_Position = pc.z > 1e-3 ? pixel_to_clip(centre + corner * (radius + 0.5)) : vec4(2.0, 2.0, 2.0, 1.0);
}
