#version 330 core
// Silhouettes (paper 3.3): Sobel over the reference buffer's six channels (faded strand ids,
// hair coverage, visible body), edges replicated at the border; ink where the magnitude passes
// the threshold, with the JAX renderer's hard step.
#include "common.glsl"
uniform sampler2D ids;
uniform sampler2D shade;  // (N.L, depth, hair coverage, visible body)
uniform float threshold;
uniform float softness;
out float ink;

void main() {
    ivec2 p = ivec2(gl_FragCoord.xy);
    ivec2 top = textureSize(ids, 0) - 1;
    vec4 gxa = vec4(0.0), gya = vec4(0.0);
    vec2 gxb = vec2(0.0), gyb = vec2(0.0);
    for (int j = -1; j <= 1; ++j) {
        for (int i = -1; i <= 1; ++i) {
            if (i == 0 && j == 0) continue;  // the centre has weight 0 in both kernels
            float kx = float(i) * (j == 0 ? 2.0 : 1.0);
            float ky = float(j) * (i == 0 ? 2.0 : 1.0);
            ivec2 q = clamp(p + ivec2(i, j), ivec2(0), top);
            vec4 a = texelFetch(ids, q, 0);
            vec2 b = texelFetch(shade, q, 0).zw;
            gxa += kx * a; gya += ky * a; gxb += kx * b; gyb += ky * b;
        }
    }
    float sq = (dot(gxa, gxa) + dot(gya, gya) + dot(gxb, gxb) + dot(gyb, gyb)) / 16.0;
    float strength = sqrt(sq + 1e-12) - 1e-6;
    ink = smoothstep01((strength - threshold) / softness + 0.5);
}
