#version 330 core
// Body pass: the head sphere ray-cast per pixel (head.glsl) starts the reference buffer (no
// strand yet; the body visible wherever it covers, and its N.L) and, at the rectangle's depth
// of 1, the "already drawn" depth the reference pass tests.
#include "common.glsl"
#include "reference_buffer.glsl"
#include "head.glsl"
uniform vec3 light_direction;
uniform bool body_shown;  // false: the body pass toggled off, no head
uniform vec3 head_px;  // the head's footprint: projected centre and reach, pixels
out uvec4 reference;

void main() {
    vec2 uv = fragment_pixel();
    if (!body_shown || distance(uv, head_px.xy) > head_px.z) {  // no head here: nothing to cast
        reference = uvec4(0u);
        return;
    }
    Head h = cast_head(uv);
    reference = pack_reference(0u, dot(h.normal, light_direction), 0.0, 0.0, h.coverage);  // no strand
}
