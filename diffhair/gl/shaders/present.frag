#version 330 core
// The viewer's last pass: the composite over a paper-white background, on the window.
uniform sampler2D composite;
uniform vec3 background;
out vec4 color;

void main() {
    vec4 c = texelFetch(composite, ivec2(gl_FragCoord.xy), 0);
    color = vec4(c.rgb * c.a + background * (1.0 - c.a), 1.0);
}
