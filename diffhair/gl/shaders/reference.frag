#version 330 core
// A hard round billboard, hidden where the body is in front of the particle's centre (the
// paper's fragment depth test). Particles come nearest-in-drawing-order first and a depth test
// keeps the first one drawn at each pixel: the painter's result, with hidden fragments rejected
// before they are shaded.
#include "common.glsl"
#include "reference_buffer.glsl"
uniform sampler2D body;  // (coverage, depth, N.L, 0)
uniform float id_range;
flat in vec3 v_disc;
flat in vec4 v_id;
flat in float v_ndotl;
flat in float v_depth;
flat in int v_behind;
out uvec4 reference;

void main() {
    vec2 d = fragment_pixel() - v_disc.xy;
    if (dot(d, d) > v_disc.z) discard;
    if (v_behind != 0) {
        vec4 b = texelFetch(body, ivec2(gl_FragCoord.xy), 0);
        if (b.x > 0.5 && v_depth > b.y) discard;
    }
    reference = pack_reference(v_id, id_range, v_ndotl, v_depth, 1.0, 0.0);
}
