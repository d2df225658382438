#version 330 core
// Composite (paper 3.5): cel-shaded body, hair tones, highlight strips on the hair, black
// outlines on top; straight RGBA.
uniform sampler2D body;
uniform sampler2D ramp;      // row 1: skin tones over N.L in [-1, 1]
uniform sampler2D diffuse;   // rgb, hair coverage
uniform sampler2D highlight;
uniform sampler2D ink;
uniform vec3 spec_color;
uniform vec3 outline_color;
out vec4 composite;

void main() {
    ivec2 p = ivec2(gl_FragCoord.xy);
    vec4 b = texelFetch(body, p, 0);
    vec4 h = texelFetch(diffuse, p, 0);
    float cov = h.a;
    float hl = texelFetch(highlight, p, 0).r * cov;
    float k = texelFetch(ink, p, 0).r;
    vec3 rgb = texture(ramp, vec2(0.5 * b.z + 0.5, 0.75)).rgb * b.x;
    float a = b.x;
    rgb = h.rgb * cov + rgb * (1.0 - cov);      a = cov + a * (1.0 - cov);
    rgb = spec_color * hl + rgb * (1.0 - hl);   a = hl + a * (1.0 - hl);
    rgb = outline_color * k + rgb * (1.0 - k);  a = k + a * (1.0 - k);
    composite = vec4(rgb / max(a, 1e-6), a);
}
