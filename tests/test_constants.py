"""One source of truth for both renderers: the GLSL takes the shared numbers from
``diffhair.constants`` (generated ``#define`` lines), no shader keeps a copy of its own, and the
formulas written in both languages (the zigzag highlight) draw the same thing."""

import re

import numpy as np
import pytest

from diffhair import Style, build, constants, head_camera
from diffhair.gl import GLRenderer, headless_context
from diffhair.gl.context import _SHADERS, shader_source
from diffhair.render import Renderer, Sharpness
from diffhair.style import Shading, Specular, Strand

#: Values too common in GLSL to scan for (0.5 centres a smooth step, 3 - 2x is its polynomial).
_COMMON = {0.5, 1.0, 2.0, 3.0}


def _shared() -> dict:
    return dict(re.findall(r"#define (\w+) (\S+)", constants.glsl_defines()))


def test_every_shader_gets_the_shared_constants():
    shared = _shared()
    assert set(shared) >= {"NEAR", "FAR", "COVERAGE_CUT", "EXTRAPOLATE", "STRIP_DEPTH_TOLERANCE",
                           "TEETH_PER_LINK", "ID_CROSS", "ID_STEP"}
    for path in sorted(_SHADERS.glob("*.vert")) + sorted(_SHADERS.glob("*.frag")):
        source = shader_source(path.name)
        for name, value in shared.items():
            assert f"#define {name} {value}" in source, (path.name, name)
        assert float(shared["STRIP_DEPTH_TOLERANCE"]) == constants.STRIP_DEPTH_TOLERANCE


def test_no_shader_keeps_a_copy_of_a_shared_number():
    """A literal in a shader equal to a shared constant is a copy that would drift."""
    values = {float(v) for v in _shared().values()} - _COMMON
    number = re.compile(r"(?<![\w.])-?\d+\.\d*(?:e-?\d+)?|(?<![\w.])-?\d+e-?\d+")
    for path in sorted(_SHADERS.iterdir()):
        code = "\n".join(line.split("//")[0] for line in path.read_text().splitlines())
        for literal in number.findall(code):
            assert float(literal) not in values, f"{path.name}: {literal} is a shared constant; use its name"


def test_shared_numbers_are_the_ones_the_identities_imply():
    from diffhair.model import simplex_vertices

    v = simplex_vertices()
    assert v.shape == (constants.ID_CHANNELS + 1, constants.ID_CHANNELS)
    assert np.isclose(v[0] @ v[1], constants.ID_CROSS) and np.isclose(np.linalg.norm(v[0] - v[1]), constants.ID_STEP)
    assert constants.max_groups(10) == 64 and constants.max_groups(100) == 400


def _curtain(n: int = 24) -> Style:
    """``n`` overlapping locks side by side, one highlight strip across all of them."""
    s = np.linspace(0.0, 1.0, 6)
    strands = [Strand(np.stack([np.full(6, x), 0.9 - 1.3 * s, 1.3 + 0.35 * np.sin(np.pi * s)], axis=1), 0.3, 1)
               for x in np.linspace(-0.9, 0.9, n)]
    spec = Specular(weight=0.5, shininess=8.0, threshold=0.55, merge_distance=0.3, link_distance=0.3, strip_width=0.25)
    return Style("curtain", strands, particles=30 * n, specular_ratio=0.5,
                 shading=Shading(light_direction=(0.0, 0.35, 1.0), specular=spec))


def _teeth(mask: np.ndarray) -> int:
    """Tooth tips along a strip: local maxima of its lower edge (image rows run down)."""
    cols = np.nonzero(mask.any(axis=0))[0]
    bottom = np.array([np.nonzero(mask[:, c])[0].max() for c in cols])
    step = np.sign(np.diff(bottom))
    step = step[step != 0]
    return int(np.sum(step[1:] < step[:-1]))


@pytest.mark.parametrize("n", [8, 24])
def test_gl_strips_of_any_length_have_the_jax_teeth(n):
    """The GL strip computes the zigzag with the JAX formula: a strip of 23 links has its 46
    teeth, not the 32 of a texture made for 16 links, stretched."""
    style = _curtain(n)
    layout, hair, shading = build(style)
    camera = head_camera(384, 384, head_box=(-8, 92, 392, 492))
    jax_layers = Renderer(layout, 384, 384)(hair, shading, camera, Sharpness.hard())
    assert int(jax_layers.stats["links"]) >= n // 2  # one long strip
    gl = GLRenderer(layout, 384, 384, ctx=headless_context())
    gl_layers = gl.render(hair, shading, camera)
    gl.release()
    a, b = gl_layers.highlight > 0.5, np.asarray(jax_layers.highlight) > 0.5
    assert (a & b).sum() / (a | b).sum() > 0.95
    assert abs(_teeth(a) - _teeth(b)) <= 1 and _teeth(b) > n // 2
