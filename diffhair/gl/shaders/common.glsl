// Shared by every pass: the camera of diffhair.camera (rows of the rotation, eye, focal lengths
// and principal point in pixels; image v runs down, pixel centres at half-integers) and the
// C1 step the JAX renderer uses at its hard settings.
uniform vec3 cam_x;
uniform vec3 cam_y;
uniform vec3 cam_z;
uniform vec3 eye;
uniform vec2 focal;
uniform vec2 principal;
uniform vec2 viewport;  // width, height in pixels

vec3 to_camera(vec3 p) {
    vec3 d = p - eye;
    return vec3(dot(cam_x, d), dot(cam_y, d), dot(cam_z, d));
}

// Image pixel (u right, v down) -> clip space.
vec4 pixel_to_clip(vec2 uv) {
    return vec4(2.0 * uv.x / viewport.x - 1.0, 1.0 - 2.0 * uv.y / viewport.y, 0.0, 1.0);
}

#ifdef FRAGMENT_SHADER
// This fragment's image pixel centre (u right, v down).
vec2 fragment_pixel() {
    return vec2(gl_FragCoord.x, viewport.y - gl_FragCoord.y);
}
#endif

float smoothstep01(float x) {
    x = clamp(x, 0.0, 1.0);
    return x * x * (3.0 - 2.0 * x);
}
