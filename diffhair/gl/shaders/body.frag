#version 330 core
// Body pass: the head sphere ray-cast per pixel -> (coverage, camera depth, N.L, 0); it also
// starts the reference buffer (no strand yet; the body visible wherever it covers, and its N.L)
// and, at the rectangle's depth of 1, the "already drawn" depth the reference pass tests.
#include "common.glsl"
#include "reference_buffer.glsl"
uniform vec3 head_center;
uniform float head_radius;
uniform vec3 light_direction;
uniform float aa_px;
uniform bool body_shown;  // false: the body pass toggled off, no head
uniform vec3 head_px;  // the head's footprint: projected centre and reach, pixels
layout(location = 0) out vec4 body;
layout(location = 1) out uvec4 reference;

void main() {
    vec2 uv = fragment_pixel();
    if (!body_shown || distance(uv, head_px.xy) > head_px.z) {  // no head here: nothing to cast
        body = vec4(0.0);
        reference = uvec4(0u);
        return;
    }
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
    float ndotl = dot(normal, light_direction);
    body = vec4(coverage, depth, ndotl, 0.0);
    reference = pack_reference(0u, ndotl, 0.0, 0.0, coverage);  // no strand; the body's N.L
}
