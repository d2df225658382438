// Silhouettes (paper 3.3): Sobel over the reference buffer -- hair coverage, visible body, and the
// topmost strand's identity scaled by its root fade and coverage. Identities are the JAX
// renderer's simplex vertices with one told apart from another by strand, not by colour: any two
// taps of one strand have the dot product 1, of two strands ID_CROSS (what the JAX renderer's
// strand_edges makes of its five colours), so every pair of strands that meet is inked. Ink
// where the magnitude passes the threshold, with the JAX renderer's hard step. It reads the edge
// texels (reference_buffer.glsl); q is the pixel's texel in the padded targets: every neighbour
// exists (constant offsets, no bounds test: the cheap fetch on a CPU rasterizer).
float outline_ink(sampler2D edges, ivec2 q, float threshold, float softness) {
    // The eight neighbours (the centre has weight 0 in both kernels; offsets must be constant).
    vec4 n[8] = vec4[8](texelFetchOffset(edges, q, 0, ivec2(-1, -1)), texelFetchOffset(edges, q, 0, ivec2(0, -1)),
                        texelFetchOffset(edges, q, 0, ivec2(1, -1)), texelFetchOffset(edges, q, 0, ivec2(-1, 0)),
                        texelFetchOffset(edges, q, 0, ivec2(1, 0)), texelFetchOffset(edges, q, 0, ivec2(-1, 1)),
                        texelFetchOffset(edges, q, 0, ivec2(0, 1)), texelFetchOffset(edges, q, 0, ivec2(1, 1)));
    const float kx[8] = float[8](-1.0, 0.0, 1.0, -2.0, 2.0, -1.0, 0.0, 1.0);
    const float ky[8] = float[8](-1.0, -2.0, -1.0, 0.0, 0.0, 1.0, 2.0, 1.0);
    vec2 gx = vec2(0.0), gy = vec2(0.0);
    int s[8];
    vec2 c[8];  // each tap's kernel weights times its faded identity's length
    vec2 sum = vec2(0.0), first_sum = vec2(0.0);
    int first = -1, second = -1;
    bool two = true;  // the taps with an identity show at most two strands (nearly all pixels)
    for (int i = 0; i < 8; ++i) {
        Edge e = unpack_edge(n[i]);
        gx += kx[i] * e.coverage;
        gy += ky[i] * e.coverage;
        s[i] = e.strand;
        float w = e.faded / ID_STEP;
        c[i] = vec2(kx[i], ky[i]) * w;
        sum += c[i];
        if (w > 0.0) {
            first = first < 0 ? s[i] : first;
            bool other = s[i] != first;
            two = two && (!other || second < 0 || s[i] == second);
            second = other && second < 0 ? s[i] : second;
            first_sum += other ? vec2(0.0) : c[i];
        }
    }
    // |sum_i c_i e_i|^2 with e_i . e_j = 1 for one strand, ID_CROSS for two:
    // ID_CROSS |sum_i c_i|^2 + (1 - ID_CROSS) sum over strands s of |sum of s's c_i|^2.
    vec2 rest = sum - first_sum;  // the second strand's (zero with one strand, or none)
    float same = dot(first_sum, first_sum) + dot(rest, rest);
    if (!two) {  // three strands or more meet here: every pair of taps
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
