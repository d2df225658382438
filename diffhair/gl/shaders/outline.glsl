// Silhouettes (paper 3.3): Sobel over the reference buffer's six channels (faded strand ids,
// hair coverage, visible body); ink where the magnitude passes the threshold, with the JAX
// renderer's hard step. Reads are clamped to the frame's content box, whose border holds
// nothing: the same as the JAX renderer's replicated image edge.
float outline_ink(usampler2D reference, ivec2 p, ivec4 box, float id_range, float threshold, float softness) {
    vec4 gxa = vec4(0.0), gya = vec4(0.0);
    vec2 gxb = vec2(0.0), gyb = vec2(0.0);
    for (int j = -1; j <= 1; ++j) {
        for (int i = -1; i <= 1; ++i) {
            if (i == 0 && j == 0) continue;  // the centre has weight 0 in both kernels
            float kx = float(i) * (j == 0 ? 2.0 : 1.0);
            float ky = float(j) * (i == 0 ? 2.0 : 1.0);
            uvec4 t = texelFetch(reference, clamp(p + ivec2(i, j), box.xy, box.zw), 0);
            vec4 a = unpack_ids(t.x, id_range);
            vec2 b = unpack_coverage(t.w);
            gxa += kx * a; gya += ky * a; gxb += kx * b; gyb += ky * b;
        }
    }
    float sq = (dot(gxa, gxa) + dot(gya, gya) + dot(gxb, gxb) + dot(gyb, gyb)) / 16.0;
    float strength = sqrt(sq + 1e-12) - 1e-6;
    return smoothstep01((strength - threshold) / softness + 0.5);
}
