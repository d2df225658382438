// The body seen through one pixel (paper 3.2's body), the JAX renderer's Body.maps: the head
// sphere and the capsules of the neck and shoulders (diffhair.body), the coverage (anti-aliased
// over aa_px pixels), the camera depth of the nearest surface and its unit normal. The body
// pass draws it; the reference pass casts it again where a splat may be behind the body (a few
// flops cost llvmpipe less than a texel fetch), so the two agree by construction.
uniform vec3 head_center;
uniform float head_radius;
uniform float aa_px;
// BODY_CAPSULES (a define, the layout's count): capsules under the head; 0 for the head alone,
// whose shaders then compile as they did before there was a body.

struct Head {
    float coverage;
    float depth;
    vec3 normal;
};

#if BODY_CAPSULES > 0
uniform vec4 capsule_a[MAX_CAPSULES];  // one end, and the radius in w
uniform vec3 capsule_b[MAX_CAPSULES];  // the other end

// One capsule: the exact first hit (its side, else the nearer end sphere); off it, the ray's
// closest approach to the axis gives the coverage, as for the sphere.
Head cast_capsule(vec3 ray, vec3 a, vec3 b, float r) {
    vec3 ab = b - a, oa = eye - a;
    float ab2 = dot(ab, ab), baoa = dot(ab, oa), oaoa = dot(oa, oa);
    float bard = dot(ray, ab), rdoa = dot(ray, oa);
    float qa = ab2 - bard * bard;
    float s = clamp((baoa - rdoa * bard) / max(qa, 1e-12), 0.0, 1.0);
    float along = s * bard - rdoa;
    float closest = sqrt(max(s * s * ab2 - 2.0 * s * baoa + oaoa - along * along, 0.0) + 1e-12);
    float qb = ab2 * rdoa - baoa * bard;
    float h = qb * qb - qa * (ab2 * oaoa - baoa * baoa - r * r * ab2);
    float t_side = (-qb - sqrt(max(h, 0.0))) / max(qa, 1e-12);
    float y = baoa + t_side * bard;
    float hit = (h >= 0.0 && qa > 1e-12 && y > 0.0 && y < ab2 && t_side > 0.0) ? t_side : FAR;
    for (int k = 0; k < 2; ++k) {
        vec3 oe = eye - (k == 0 ? a : b);
        float pb = dot(ray, oe);
        float ph = pb * pb - (dot(oe, oe) - r * r);
        float t_end = -pb - sqrt(max(ph, 0.0));
        hit = (ph >= 0.0 && t_end > 0.0) ? min(hit, t_end) : hit;
    }
    float t = hit < FAR ? hit : along;
    float depth = t * dot(ray, cam_z);
    float scale = sqrt(focal.x * focal.y) / max(depth, 1e-6);
    float coverage = smoothstep01((r - closest) * scale / aa_px + 0.5);
    vec3 rel = eye + t * ray - a;
    return Head(coverage, depth, (rel - clamp(dot(rel, ab) / ab2, 0.0, 1.0) * ab) / r);
}

#endif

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
#if BODY_CAPSULES == 0
    return Head(coverage, depth, (eye + t * ray - head_center) / head_radius);
#else
    Head near = Head(coverage, depth, (eye + t * ray - head_center) / head_radius);
    // The nearest surface the pixel mostly sees; where none covers half of it, the nearest.
    float key = depth + (coverage >= 0.5 ? 0.0 : FAR);
    float most = coverage;
    for (int i = 0; i < BODY_CAPSULES; ++i) {
        Head c = cast_capsule(ray, capsule_a[i].xyz, capsule_b[i], capsule_a[i].w);
        float k = c.depth + (c.coverage >= 0.5 ? 0.0 : FAR);
        if (k < key) {
            key = k;
            near = c;
        }
        most = max(most, c.coverage);
    }
    near.coverage = most;
    return near;
#endif
}
