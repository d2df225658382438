#version 330 core
// Diffuse pass (paper 3.4.1), deferred: the toon ramp applied per pixel to the N.L the reference
// pass left there, so tone regions have clean boundaries (not the paper's figure-10 bands).
uniform sampler2D shade;
uniform sampler2D ramp;  // row 0: hair tones over N.L in [-1, 1]
out vec4 diffuse;

void main() {
    vec4 s = texelFetch(shade, ivec2(gl_FragCoord.xy), 0);
    diffuse = vec4(texture(ramp, vec2(0.5 * s.x + 0.5, 0.25)).rgb, s.z);
}
