#version 330 core
// A screen-space pass over the frame's content rectangle only (the head and the hair, with the
// outline's reach): the rest of every target is cleared, so no pixel there needs a shader.
uniform vec4 rect;  // x0, y0, x1, y1 in clip space
void main() {
    vec2 corner = vec2(float(gl_VertexID & 1), float((gl_VertexID >> 1) & 1));
    gl_Position = vec4(mix(rect.xy, rect.zw, corner), 1.0, 1.0);  // depth 1: the body pass starts the depth
}
