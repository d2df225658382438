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
    float cx[8], cy[8];
    float sq = 0.0;
    for (int i = 0; i < 8; ++i) {
        vec2 c = unpack_coverage(n[i].w);
        gx += kx[i] * c;
        gy += ky[i] * c;
        s[i] = unpack_strand(n[i].x);
        float w = s[i] >= 0 ? unpack_fade(n[i].x) * c.x / ID_STEP : 0.0;
        cx[i] = kx[i] * w;
        cy[i] = ky[i] * w;
        sq += cx[i] * cx[i] + cy[i] * cy[i];
    }
    for (int i = 0; i < 8; ++i) {
        for (int j = i + 1; j < 8; ++j) {
            sq += 2.0 * (s[i] == s[j] ? 1.0 : ID_CROSS) * (cx[i] * cx[j] + cy[i] * cy[j]);
        }
    }
    sq = (sq + dot(gx, gx) + dot(gy, gy)) / 16.0;
    float strength = sqrt(max(sq, 0.0) + 1e-12) - 1e-6;
    return smoothstep01((strength - threshold) / softness + 0.5);
}
