// Silhouettes (paper 3.3): Sobel over the reference buffer -- hair coverage, visible body, and the
// topmost strand's identity scaled by its root fade and coverage. Identities are the JAX
// renderer's simplex vertices with one told apart from another by strand, not by colour: any two
// taps of one strand have the dot product 1, of two strands ID_CROSS (what the JAX renderer's
// strand_edges makes of its five colours), so every pair of strands that meet is inked. Ink
// where the magnitude passes the threshold, with the JAX renderer's hard step. q is the pixel's
// texel in the padded reference buffer: every neighbour exists (constant offsets, no bounds
// test: the cheap fetch on a CPU rasterizer).
float outline_ink(usampler2D reference, ivec2 q, float threshold, float softness) {
    // The eight neighbours (the centre has weight 0 in both kernels; offsets must be constant).
    uvec4 n[8] = uvec4[8](texelFetchOffset(reference, q, 0, ivec2(-1, -1)), texelFetchOffset(reference, q, 0, ivec2(0, -1)),
                          texelFetchOffset(reference, q, 0, ivec2(1, -1)), texelFetchOffset(reference, q, 0, ivec2(-1, 0)),
                          texelFetchOffset(reference, q, 0, ivec2(1, 0)), texelFetchOffset(reference, q, 0, ivec2(-1, 1)),
                          texelFetchOffset(reference, q, 0, ivec2(0, 1)), texelFetchOffset(reference, q, 0, ivec2(1, 1)));
    const float kx[8] = float[8](-1.0, 0.0, 1.0, -2.0, 2.0, -1.0, 0.0, 1.0);
    const float ky[8] = float[8](-1.0, -2.0, -1.0, 0.0, 0.0, 1.0, 2.0, 1.0);
    vec2 gx = vec2(0.0), gy = vec2(0.0);
    int s[8];
    vec2 c[8];  // each tap's kernel weights times its faded identity's length
    vec2 sum = vec2(0.0);
    int first = -1;
    bool one = true;  // all taps with an identity show one strand (most pixels): no pair terms
    for (int i = 0; i < 8; ++i) {
        vec2 cov = unpack_coverage(n[i].w);
        gx += kx[i] * cov;
        gy += ky[i] * cov;
        s[i] = unpack_strand(n[i].x);
        float w = s[i] >= 0 ? unpack_fade(n[i].x) * cov.x / ID_STEP : 0.0;
        c[i] = vec2(kx[i], ky[i]) * w;
        sum += c[i];
        if (w > 0.0) {
            first = first < 0 ? s[i] : first;
            one = one && s[i] == first;
        }
    }
    // |sum_i c_i e_i|^2 with e_i . e_j = 1 for one strand, ID_CROSS for two:
    // ID_CROSS |sum_i c_i|^2 + (1 - ID_CROSS) sum over pairs of one strand of c_i . c_j.
    float same = dot(sum, sum);
    if (!one) {
        same = 0.0;
        for (int i = 0; i < 8; ++i) {
            vec2 acc = c[i];
            for (int j = i + 1; j < 8; ++j) {
                acc += s[i] == s[j] ? 2.0 * c[j] : vec2(0.0);
            }
            same += dot(c[i], acc);
        }
    }
    float sq = ID_CROSS * dot(sum, sum) + (1.0 - ID_CROSS) * same;
    sq = (sq + dot(gx, gx) + dot(gy, gy)) / 16.0;
    float strength = sqrt(max(sq, 0.0) + 1e-12) - 1e-6;
    return smoothstep01((strength - threshold) / softness + 0.5);
}
