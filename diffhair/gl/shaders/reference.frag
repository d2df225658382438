#version 330 core
// A hard round billboard, hidden where the body is in front of the particle's centre (the
// paper's fragment depth test). Later particles overwrite earlier ones: the painter's order.
#include "common.glsl"
uniform sampler2D body;  // (coverage, depth, N.L, 0)
in vec2 centre;
in float radius;
flat in vec4 v_id;
flat in float v_ndotl;
flat in float v_depth;
layout(location = 0) out vec4 ids;
layout(location = 1) out vec4 shade;  // (N.L, depth, hair coverage, visible body)

void main() {
    vec2 d = fragment_pixel() - centre;
    if (dot(d, d) > radius * radius) discard;
    vec4 b = texelFetch(body, ivec2(gl_FragCoord.xy), 0);
    if (b.x > 0.5 && v_depth > b.y) discard;
    ids = v_id;
    shade = vec4(v_ndotl, v_depth, 1.0, 0.0);
}
