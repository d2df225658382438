"""Property-based tests (hypothesis) of the style loader and the model: whatever a style file
holds, loading it either gives a style or raises StyleError; every style it accepts builds,
renders without NaN in either renderer, and saves and loads back to itself."""

import json
import math
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from diffhair.camera import head_camera
from diffhair.errors import StyleError
from diffhair.model import build, pad_model, particles_jit
from diffhair.style import load_style, save_style, style_from_dict, style_to_dict
from diffhair.templates import template

# Any JSON value, NaN and infinities included (Python's json writes and reads them).
json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-10**12, 10**12) | st.floats() | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner, max_size=4),
    max_leaves=12)

BASE = style_to_dict(template("bob"))
FIELDS = [("head", "center"), ("head", "radius"), ("model", "particles"), ("model", "shift_x"),
          ("model", "specular_ratio"), ("model", "seed"), ("shading", "light_direction"),
          ("shading", "light_color"), ("shading", "hair_tones"), ("shading", "outline"),
          ("shading", "specular"), ("strands",), ("name",), ("version",), ("format",)]


@st.composite
def mutated_styles(draw):
    """A real style with some fields replaced by anything, or deleted."""
    d = json.loads(json.dumps(BASE))
    for path in draw(st.lists(st.sampled_from(FIELDS), min_size=1, max_size=4)):
        node = d
        for k in path[:-1]:
            node = node.setdefault(k, {}) if isinstance(node, dict) else {}
        if isinstance(node, dict):
            if draw(st.booleans()):
                node[path[-1]] = draw(json_values)
            else:
                node.pop(path[-1], None)
    return d


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(mutated_styles())
def test_any_mutation_is_a_style_or_a_style_error(d):
    try:
        style_from_dict(d)
    except StyleError as e:
        assert "\n" not in str(e)


# The smallest style file: the required fields only (129 bytes); everything else has a default.
MINIMAL = (b'{"format":"diffhair-style","version":1,"head":{"center":[0,0,0],"radius":1},'
           b'"strands":[{"points":[[0,1,0],[0,2,0]],"width":0.1}]}')
# What byte edits put in: JSON's own characters, so that most edits still parse and reach the
# style checks (random bytes almost never do: they test only the JSON reader).
JSON_BYTES = b'0123456789.-+eE,:[]{}" nultrfasxyzwidhpoc'


def _load_bytes(tmp_path_factory, data: bytes):
    """The style ``data`` holds, or the StyleError's message (one line, always)."""
    path = tmp_path_factory.mktemp("bytes") / "s.json"
    path.write_bytes(data)
    try:
        return load_style(path)
    except StyleError as e:
        assert "\n" not in str(e) and str(e)
        return str(e)


def test_a_minimal_style_file_loads_with_the_documented_defaults(tmp_path_factory):
    from diffhair.style import Shading

    style = _load_bytes(tmp_path_factory, MINIMAL)
    assert not isinstance(style, str), style
    assert style.shading == Shading() and style.particles == 2000 and style.strands[0].level == 1
    assert style_to_dict(style_from_dict(style_to_dict(style))) == style_to_dict(style)


@st.composite
def edited_bytes(draw, base: bytes = MINIMAL):
    data = bytearray(base)
    for _ in range(draw(st.integers(1, 4))):
        at = draw(st.integers(0, len(data)))
        kind = draw(st.sampled_from(["replace", "insert", "delete"]))
        byte = draw(st.sampled_from(JSON_BYTES) | st.integers(0, 255))
        if kind == "insert" or at == len(data):
            data.insert(at, byte)
        elif kind == "replace":
            data[at] = byte
        else:
            del data[at]
    return bytes(data)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.binary(max_size=300) | st.text(max_size=300).map(str.encode) | edited_bytes())
def test_any_bytes_are_a_style_or_a_style_error(tmp_path_factory, data):
    """Random bytes, and byte edits of the smallest style file (which reach past the JSON reader
    into every check of the format): a style that saves and loads back to itself, or one line."""
    style = _load_bytes(tmp_path_factory, data)
    if not isinstance(style, str):
        path = tmp_path_factory.mktemp("saved") / "s.json"
        save_style(style, path)
        assert style_to_dict(load_style(path)) == style_to_dict(style)


def test_byte_edits_reach_the_style_checks(tmp_path_factory):
    """The edits above are worth running: of 300 (a fixed seed), a good share are JSON that the
    style checks must judge, some refused and some accepted, not just unparseable text."""
    outcomes = {"not json": 0, "refused": 0, "accepted": 0}
    rng = np.random.default_rng(0)
    for _ in range(300):
        data = bytearray(MINIMAL)
        for _ in range(rng.integers(1, 3)):
            at = int(rng.integers(0, len(data)))
            data[at] = JSON_BYTES[rng.integers(0, len(JSON_BYTES))]
        result = _load_bytes(tmp_path_factory, bytes(data))
        if isinstance(result, str):
            outcomes["not json" if "not valid JSON" in result else "refused"] += 1
        else:
            outcomes["accepted"] += 1
    assert outcomes["refused"] >= 45 and outcomes["accepted"] >= 3, outcomes


# ----------------------------------------------------------------------------- accepted styles

N_STRANDS, N_POINTS, PARTICLES, SIZE = 5, 6, 120, 48
coords = st.floats(-3.0, 3.0, allow_nan=False, width=32)
unit = st.floats(0.0, 1.0, width=32)


@st.composite
def valid_styles(draw):
    """Styles in the accepted range, edge cases included: repeated control points, tiny and
    large widths, near-parallel light, tones at the threshold limits, zero highlight."""
    n = draw(st.integers(1, N_STRANDS))
    strands = []
    for _ in range(n):
        pts = draw(st.lists(st.tuples(coords, coords, coords), min_size=2, max_size=N_POINTS))
        if draw(st.booleans()):  # a repeated control point
            k = draw(st.integers(0, len(pts) - 1))
            pts = pts[:k + 1] + [pts[k]] + pts[k + 1:N_POINTS - 1]
        if np.ptp(np.asarray(pts), axis=0).max() < 1e-3:
            pts[-1] = (pts[-1][0], pts[-1][1] + 0.5, pts[-1][2])
        strands.append({"points": [list(map(float, p)) for p in pts],
                        "width": draw(st.floats(1e-3, 1.5)), "level": draw(st.integers(0, 2))})
    light = draw(st.tuples(coords, coords, coords).filter(lambda v: math.hypot(*v) > 1e-3))
    spec = {"ks": draw(st.floats(0, 5)), "weight": draw(unit), "shininess": draw(st.floats(0.1, 200)),
            "threshold": draw(st.floats(0, 2)), "merge_distance": draw(st.floats(0, 2)),
            "link_distance": draw(st.floats(0, 3)), "strip_width": draw(st.floats(0, 1)),
            "zigzag": draw(st.floats(0, 4)), "color": [draw(unit) for _ in range(3)]}
    thresholds = sorted(set(draw(st.lists(st.floats(-1, 1), min_size=1, max_size=3))))
    d = json.loads(json.dumps(BASE))
    d.update(strands=strands)
    d["model"].update(particles=PARTICLES, specular_ratio=draw(st.floats(0.05, 1.0)))
    d["shading"].update(light_direction=list(light), specular=spec,
                        hair_tones={"thresholds": thresholds,
                                    "colors": [[draw(unit) for _ in range(3)] for _ in range(len(thresholds) + 1)]})
    d["shading"]["outline"]["threshold"] = draw(st.floats(1e-3, 2))
    return style_from_dict(d)


@pytest.fixture(scope="module")
def jax_renderer_config():
    """One capacity plan for every example (the models are padded to one size), so the JAX
    renderer compiles once."""
    from diffhair.render import RenderConfig

    return RenderConfig(SIZE, SIZE)


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                 HealthCheck.function_scoped_fixture])
@given(style=valid_styles())
def test_accepted_styles_render_without_nan_and_round_trip(tmp_path_factory, jax_renderer_config, style):
    from diffhair.gl import GLRenderer
    from diffhair.render import Renderer, Sharpness

    path = tmp_path_factory.mktemp("style") / "s.json"
    save_style(style, path)
    assert style_to_dict(load_style(path)) == style_to_dict(style)  # save-load is the identity, bit for bit

    layout, hair, shading = build(style)
    parts = particles_jit(layout, hair)
    for field in ("position", "tangent", "normal", "width"):
        assert np.isfinite(np.asarray(getattr(parts, field))).all(), field
    camera = head_camera(SIZE, SIZE, head_center=style.head_center, head_radius=style.head_radius, yaw_deg=20.0)

    padded, phair = pad_model(layout, hair, N_STRANDS + 1, N_POINTS + 1, PARTICLES)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # capacity warnings: dropped splats, not NaN
        layers = Renderer(padded, SIZE, SIZE, config=jax_renderer_config)(phair, shading, camera, Sharpness.soft())
        gl = GLRenderer(layout, SIZE, SIZE)
        gl_layers = gl.render(hair, shading, camera)
        gl.release()
    for name in ("composite", "coverage", "outline", "highlight", "depth"):
        assert np.isfinite(np.asarray(getattr(layers, name))).all(), f"jax {name}"
        assert np.isfinite(getattr(gl_layers, name)).all(), f"gl {name}"


def test_property_tests_draw_the_same_examples_on_every_run():
    """CI runs the examples a developer ran: the profile tests/conftest.py loads is derandomized."""
    import os

    from hypothesis import settings as current

    if os.environ.get("HYPOTHESIS_PROFILE", "repeatable") == "repeatable":
        assert current.default.derandomize and current.default.database is None
