// The head sphere seen through one pixel (paper 3.2's body), the JAX renderer's Body.maps: the
// coverage (anti-aliased over aa_px pixels), the camera depth of the near surface and its unit
// normal. The body pass draws it; the reference pass casts it again where a splat may be behind
// the head (a few flops cost llvmpipe less than a texel fetch), so the two agree by construction.
uniform vec3 head_center;
uniform float head_radius;
uniform float aa_px;

struct Head {
    float coverage;
    float depth;
    vec3 normal;
};

Head cast_head(vec2 uv) {
    vec3 dc = vec3((uv - principal) / focal, 1.0);
    vec3 ray = normalize(dc.x * cam_x + dc.y * cam_y + dc.z * cam_z);
    vec3 oc = eye - head_center;
    float b = dot(ray, oc);
    float miss = max(dot(oc, oc) - b * b, 0.0);
    float closest = sqrt(miss + 1e-12);
    float t = -b - sqrt(max(head_radius * head_radius - miss, 0.0));
    float depth = t * dot(ray, cam_z);
    float scale = sqrt(focal.x * focal.y) / max(depth, 1e-6);
    float coverage = smoothstep01((head_radius - closest) * scale / aa_px + 0.5);
    return Head(coverage, depth, (eye + t * ray - head_center) / head_radius);
}
