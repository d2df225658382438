#version 330 core
// Body pass: the head sphere ray-cast per pixel -> (coverage, camera depth, N.L, 0); it also
// starts the reference buffer: no strand yet, and the body visible wherever it covers.
#include "common.glsl"
uniform vec3 head_center;
uniform float head_radius;
uniform vec3 light_direction;
uniform float aa_px;
layout(location = 0) out vec4 body;
layout(location = 1) out vec4 ids;
layout(location = 2) out vec4 shade;  // (N.L, depth, hair coverage, visible body)

void main() {
    vec2 uv = fragment_pixel();
    vec3 dc = vec3((uv - principal) / focal, 1.0);
    vec3 ray = normalize(dc.x * cam_x + dc.y * cam_y + dc.z * cam_z);
    vec3 oc = eye - head_center;
    float b = dot(ray, oc);
    float miss = max(dot(oc, oc) - b * b, 0.0);
    float closest = sqrt(miss + 1e-12);
    float t = -b - sqrt(max(head_radius * head_radius - miss, 0.0));
    vec3 point = eye + t * ray;
    float depth = t * dot(ray, cam_z);
    float scale = sqrt(focal.x * focal.y) / max(depth, 1e-6);
    float coverage = smoothstep01((head_radius - closest) * scale / aa_px + 0.5);
    vec3 normal = (point - head_center) / head_radius;
    body = vec4(coverage, depth, dot(normal, light_direction), 0.0);
    ids = vec4(0.0);
    shade = vec4(0.0, 0.0, 0.0, coverage);
}
