// Silhouettes (paper 3.3): Sobel over the reference buffer's six channels (faded strand ids,
// hair coverage, visible body); ink where the magnitude passes the threshold, with the JAX
// renderer's hard step. q is the pixel's texel in the padded reference buffer: every
// neighbour exists (constant offsets, no bounds test: the cheap fetch on a CPU rasterizer).
void sobel_tap(uvec4 t, float kx, float ky, float id_range, inout vec4 gxa, inout vec4 gya, inout vec2 gxb,
               inout vec2 gyb) {
    vec4 a = unpack_ids(t.x, id_range);
    vec2 b = unpack_coverage(t.w);
    gxa += kx * a; gya += ky * a; gxb += kx * b; gyb += ky * b;
}

float outline_ink(usampler2D reference, ivec2 q, float id_range, float threshold, float softness) {
    vec4 gxa = vec4(0.0), gya = vec4(0.0);
    vec2 gxb = vec2(0.0), gyb = vec2(0.0);
    // The centre has weight 0 in both kernels. (Offsets must be constant expressions.)
    sobel_tap(texelFetchOffset(reference, q, 0, ivec2(-1, -1)), -1.0, -1.0, id_range, gxa, gya, gxb, gyb);
    sobel_tap(texelFetchOffset(reference, q, 0, ivec2(0, -1)), 0.0, -2.0, id_range, gxa, gya, gxb, gyb);
    sobel_tap(texelFetchOffset(reference, q, 0, ivec2(1, -1)), 1.0, -1.0, id_range, gxa, gya, gxb, gyb);
    sobel_tap(texelFetchOffset(reference, q, 0, ivec2(-1, 0)), -2.0, 0.0, id_range, gxa, gya, gxb, gyb);
    sobel_tap(texelFetchOffset(reference, q, 0, ivec2(1, 0)), 2.0, 0.0, id_range, gxa, gya, gxb, gyb);
    sobel_tap(texelFetchOffset(reference, q, 0, ivec2(-1, 1)), -1.0, 1.0, id_range, gxa, gya, gxb, gyb);
    sobel_tap(texelFetchOffset(reference, q, 0, ivec2(0, 1)), 0.0, 2.0, id_range, gxa, gya, gxb, gyb);
    sobel_tap(texelFetchOffset(reference, q, 0, ivec2(1, 1)), 1.0, 1.0, id_range, gxa, gya, gxb, gyb);
    float sq = (dot(gxa, gxa) + dot(gya, gya) + dot(gxb, gxb) + dot(gyb, gyb)) / 16.0;
    float strength = sqrt(sq + 1e-12) - 1e-6;
    return smoothstep01((strength - threshold) / softness + 0.5);
}
