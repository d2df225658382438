"""Numbers both renderers use, written once.

The JAX renderer imports them; the OpenGL shaders get the same values as ``#define`` lines that
:func:`glsl_defines` writes and :func:`diffhair.gl.context.shader_source` puts at the top of every
shader, so a value changed here changes both (``tests/test_constants.py`` fails if a shader
keeps a number of its own).
"""

from __future__ import annotations

import math

#: Camera depth (world units) below which a point is behind the eye: nothing there is drawn.
NEAR = 1.0e-3
#: Where no surface is, depth reads as this (camera units).
FAR = 1.0e6
#: Smallest splat radius, pixels (a strand thinner than this is still a hairline).
MIN_RADIUS_PX = 1.0e-3
#: A splat's footprint reaches this far past its anti-aliased edge, pixels (rounding slack).
FOOTPRINT_SLACK_PX = 0.01
#: A pixel "has" hair (or head) where its coverage passes this: the depth layer, the strips'
#: occlusion test and the GL body test use it.
COVERAGE_CUT = 0.5
#: Features are interpolated along a segment splat by its axis coordinate t (0 at its start, 1
#: at its end) and extrapolated over its round caps, with t held to [-EXTRAPOLATE, 1 + EXTRAPOLATE].
EXTRAPOLATE = 3.0
#: A highlight strip is hidden only behind hair nearer than it by more than this share of the
#: head radius (the strip lies on the hair's surface, a little in front of or behind it).
STRIP_DEPTH_TOLERANCE = 0.25
#: Zigzag teeth per link of a highlight strip (paper 3.4.2: the texture runs per link).
TEETH_PER_LINK = 2
#: A strip segment reaches this far past its end points along the strip, pixels.
STRIP_END_PX = 0.5
#: Channels of the reference buffer's strand identity: its vectors are the vertices of a regular
#: simplex, unit length, any two with the dot product ID_CROSS, ID_STEP apart (the identities are
#: divided by ID_STEP, so a strand-to-strand edge responds like a hair-to-background edge).
ID_CHANNELS = 4
ID_CROSS = -1.0 / ID_CHANNELS
ID_STEP = math.sqrt(2.0 * (1.0 - ID_CROSS))


def max_groups(n_strands: int) -> int:
    """Merged highlight points a view may have (both renderers size their buffers by it)."""
    return max(64, 4 * int(n_strands))


#: Capsules of the body under the head a style may have (GL passes them as a uniform array).
MAX_CAPSULES = 6


def glsl_defines() -> str:
    """The constants above as GLSL ``#define`` lines."""
    values = {"NEAR": NEAR, "FAR": FAR, "MIN_RADIUS_PX": MIN_RADIUS_PX, "FOOTPRINT_SLACK_PX": FOOTPRINT_SLACK_PX,
              "COVERAGE_CUT": COVERAGE_CUT, "EXTRAPOLATE": EXTRAPOLATE,
              "STRIP_DEPTH_TOLERANCE": STRIP_DEPTH_TOLERANCE, "TEETH_PER_LINK": float(TEETH_PER_LINK),
              "STRIP_END_PX": STRIP_END_PX, "ID_CROSS": ID_CROSS, "ID_STEP": ID_STEP}
    return "\n".join([*(f"#define {k} {float(v)!r}" for k, v in values.items()), f"#define MAX_CAPSULES {MAX_CAPSULES}"]) + "\n"
