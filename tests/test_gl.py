"""The OpenGL renderer (headless EGL: Mesa's llvmpipe here) against the JAX renderer at hard
settings, its layers, pass toggles, and the command line's default backend."""

import numpy as np
import pytest
from PIL import Image

from diffhair import build, head_camera, template
from diffhair.cli import main
from diffhair.fit.metrics import chamfer, iou
from diffhair.gl import GLRenderer, headless_context
from diffhair.model import pad_model
from diffhair.render import Renderer, Sharpness
from diffhair.render.pipeline import _larger
from diffhair.templates import TEMPLATES

SIZE = 256


@pytest.fixture(scope="module")
def ctx():
    return headless_context()


@pytest.fixture(scope="module")
def jax_renders():
    """Every template rendered by JAX at hard settings. The models are padded to one size and
    share one capacity plan, so the renderer compiles once for all of them."""
    models = {name: build(template(name)) for name in TEMPLATES}
    sizes = [max(len(l.counts) for l, _, _ in models.values()), max(h.points.shape[1] for _, h, _ in models.values()),
             max(l.n_specular for l, _, _ in models.values())]
    views, config = {}, None
    for name, (layout, hair, shading) in models.items():
        style = template(name)
        camera = head_camera(SIZE, SIZE, head_center=style.head_center, head_radius=style.head_radius)
        padded, phair = pad_model(layout, hair, *sizes)
        views[name] = (layout, hair, shading, camera, padded, phair)
        plan = Renderer(padded, SIZE, SIZE).plan(phair, shading, camera, Sharpness.hard())
        config = plan if config is None else _larger(config, plan)
    out = {}
    for name, (layout, hair, shading, camera, padded, phair) in views.items():
        layers = Renderer(padded, SIZE, SIZE, config=config)(phair, shading, camera, Sharpness.hard())
        out[name] = (layout, hair, shading, camera, layers)
    return out


@pytest.mark.parametrize("name", list(TEMPLATES))
def test_gl_matches_the_jax_renderer_at_hard_settings(ctx, jax_renders, name):
    layout, hair, shading, camera, want = jax_renders[name]
    gl = GLRenderer(layout, SIZE, SIZE, ctx=ctx)
    got = gl.render(hair, shading, camera)
    gl.release()
    hair_gl, hair_jax = got.coverage > 0.5, np.asarray(want.coverage) > 0.5
    assert iou(hair_gl, hair_jax) >= 0.97
    assert chamfer(got.outline > 0.5, np.asarray(want.outline) > 0.5) <= 1.0
    # Same tones where both have hair (deferred ramp on the same N.L).
    both = hair_gl & hair_jax
    diff = np.abs(got.diffuse - np.asarray(want.diffuse))[both].max(axis=-1)
    assert np.mean(diff > 0.05) < 0.03
    # The highlight strips land on the same pixels.
    hl_gl, hl_jax = got.highlight > 0.5, np.asarray(want.highlight) > 0.5
    assert hl_jax.any() and iou(hl_gl, hl_jax) > 0.8


def test_layers_are_well_formed_and_passes_toggle(ctx):
    style = template("bob")
    layout, hair, shading = build(style)
    camera = head_camera(128, 96, head_center=style.head_center, head_radius=style.head_radius)
    gl = GLRenderer(layout, 128, 96, ctx=ctx)
    full = gl.render(hair, shading, camera)
    assert full.composite.shape == (96, 128, 4) and full.coverage.shape == (96, 128)
    for layer in (full.composite, full.coverage, full.outline, full.highlight, full.diffuse):
        assert np.isfinite(layer).all() and layer.min() >= 0.0 and layer.max() <= 1.0 + 1e-6
    assert (full.highlight <= full.coverage + 1e-6).all()  # highlight only on hair
    assert full.depth[full.coverage > 0.5].min() > 0 and (full.depth[full.coverage < 0.5] == 0).all()
    gl.enabled["outline"] = gl.enabled["highlight"] = False
    bare = gl.render(hair, shading, camera)
    assert full.outline.sum() > 50 and bare.outline.sum() == 0 and bare.highlight.sum() == 0
    np.testing.assert_array_equal(bare.coverage, full.coverage)
    gl.enabled["body"] = False
    no_body = gl.render(hair, shading, camera)
    # Without the head, hair behind it shows: more hair, and no skin.
    assert no_body.coverage.sum() > full.coverage.sum()
    gl.release()


def _with_bust(style):
    from diffhair.body import bust

    return style.replace(body=tuple(map(tuple, bust(style.head_center, style.head_radius))))


def test_gl_casts_the_neck_and_shoulders_as_the_jax_renderer_does(ctx):
    """A style with a body: the same body, the same hair in front of it and hidden behind it."""
    style = _with_bust(template("long"))
    layout, hair, shading = build(style)
    size = 128
    camera = head_camera(size, size, head_center=style.head_center, head_radius=style.head_radius, pitch_deg=-10)
    want = Renderer(layout, size, size)(hair, shading, camera, Sharpness.hard())
    gl = GLRenderer(layout, size, size, ctx=ctx)
    got = gl.render(hair, shading, camera)
    gl.release()
    bare = GLRenderer(build(template("long"))[0], size, size, ctx=ctx)
    no_body = bare.render(hair, shading, camera)
    bare.release()
    body_gl, body_jax = got.composite[..., 3] > 0.5, np.asarray(want.composite)[..., 3] > 0.5
    assert iou(body_gl, body_jax) >= 0.99
    assert body_jax[-10:].mean() > 0.8  # the shoulders fill the bottom of the view
    hair_gl, hair_jax = got.coverage > 0.5, np.asarray(want.coverage) > 0.5
    assert iou(hair_gl, hair_jax) >= 0.97
    assert chamfer(got.outline > 0.5, np.asarray(want.outline) > 0.5) <= 1.0
    hidden = (no_body.coverage > 0.5) & ~hair_gl  # behind the neck and shoulders
    assert hidden.sum() > 30 and not (hair_gl & ~(no_body.coverage > 0.5)).any()


@pytest.mark.parametrize("name", ["long", "spiky", "long with a bust"])
def test_fast_paths_draw_exactly_what_the_slow_paths_draw(ctx, name):
    """Skipping the body test where the head cannot hide a particle (and particles it hides
    wholly), the content rectangle, nearest-first drawing behind a depth test and runs of
    splats drawn as one quad, against one quad a splat and every fragment tested over the whole
    image: the same pixels, bit for bit."""
    from diffhair.gl import renderer as gl_renderer

    style = _with_bust(template("long")) if name == "long with a bust" else template(name)
    layout, hair, shading = build(style)
    fast, slow = GLRenderer(layout, 160, 120, ctx=ctx), GLRenderer(layout, 160, 120, ctx=ctx)
    slow.cull, slow.run = False, 1
    whole = gl_renderer.content_rect
    views = [dict(yaw_deg=y, pitch_deg=p) for y, p in ((0, 0), (40, 10), (-75, -20), (180, 0))]
    views.append(dict(head_box=(20, 10, 140, 130)))  # close up: the hair leaves the image
    try:
        for view in views:
            camera = head_camera(160, 120, head_center=style.head_center, head_radius=style.head_radius, **view)
            got = fast.render(hair, shading, camera)
            gl_renderer.content_rect = lambda camera, *a, **k: (0, 0, camera.width, camera.height)
            want = slow.render(hair, shading, camera)
            gl_renderer.content_rect = whole
            x0, y0, x1, y1 = got.stats["content_rect"]
            assert (x1 - x0) * (y1 - y0) < 160 * 120 or "head_box" in view
            assert got.stats["runs"] < 0.5 * want.stats["runs"] and want.stats["runs"] == want.stats["particles"]
            for layer in ("reference", "coverage", "outline", "diffuse", "highlight", "composite", "depth"):
                np.testing.assert_array_equal(getattr(got, layer), getattr(want, layer), err_msg=f"{layer} {view}")
    finally:
        gl_renderer.content_rect = whole
        fast.release()
        slow.release()


def test_render_cli_uses_gl_by_default_and_agrees_with_jax(tmp_path):
    style = tmp_path / "s.json"
    main(["templates", "--export", "long", str(style)])
    for backend in ("gl", "jax"):
        args = ["render", str(style), "--out", str(tmp_path / f"{backend}.png"), "--size", "160,128",
                "--layer", "hair"]
        assert main(args + ([] if backend == "gl" else ["--backend", "jax"])) == 0
    masks = {}
    for backend in ("gl", "jax"):
        with Image.open(tmp_path / f"{backend}.png") as im:
            assert im.size == (160, 128) and im.mode == "RGBA"
            masks[backend] = np.asarray(im)[..., 3] > 127
    assert iou(masks["gl"], masks["jax"]) >= 0.97


def test_view_without_a_display_is_one_line_and_exit_2(tmp_path):
    import os
    import subprocess
    import sys

    style = tmp_path / "s.json"
    main(["templates", "--export", "bob", str(style)])
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    r = subprocess.run([sys.executable, "-m", "diffhair.cli", "view", str(style)], capture_output=True, text=True,
                       env=env)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "no display" in r.stderr


def test_view_window_shows_what_the_headless_renderer_draws(tmp_path):
    """The window under a virtual X display (Xvfb, which .ci/run installs): its last frame is
    the headless render."""
    import shutil
    import subprocess
    import sys

    from tests.needs import missing

    try:
        import glfw  # noqa: F401
    except ImportError:
        missing("glfw is not installed (the test extras install it)")
    if shutil.which("xvfb-run") is None:
        missing("xvfb-run is not installed (Debian's xvfb)")
    style = tmp_path / "s.json"
    main(["templates", "--export", "bob", str(style)])
    shot, want = tmp_path / "window.png", tmp_path / "headless.png"
    r = subprocess.run(["xvfb-run", "-a", "-s", "-screen 0 640x480x24", sys.executable, "-m", "diffhair.cli", "view",
                        str(style), "--size", "200", "--frames", "3", "--screenshot", str(shot)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert main(["render", str(style), "--out", str(want), "--size", "200"]) == 0
    with Image.open(want) as im:
        a = np.asarray(im.convert("RGBA"), np.float64) / 255.0
    with Image.open(shot) as im:
        b = np.asarray(im.convert("RGB"), np.float64) / 255.0
    over_white = a[..., :3] * a[..., 3:] + (1.0 - a[..., 3:])
    assert b.shape == over_white.shape and np.abs(b - over_white).mean() < 0.01
    assert (np.abs(b - 1.0).sum(-1) > 0.1).mean() > 0.1  # something is drawn


def test_a_size_beyond_the_gl_buffers_is_one_line_and_exit_2(tmp_path, capsys):
    style = tmp_path / "s.json"
    main(["templates", "--export", "bob", str(style)])
    assert main(["render", str(style), "--out", str(tmp_path / "x.png"), "--size", "8192"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "GiB of render targets" in err[0] and not (tmp_path / "x.png").exists()


def _strand_sobel_ink(layers, threshold: float, softness: float) -> tuple[np.ndarray, np.ndarray]:
    """The outline's ink from a frame's read-back reference layers, in numpy: the Sobel of hair
    and body coverage, and of the strands' identities (any two taps of one strand with the dot
    product 1, of two strands ID_CROSS) weighted by root fade and coverage; and how many strands
    the taps of each pixel show."""
    from diffhair.constants import ID_CROSS

    ref = layers.reference
    w = np.linalg.norm(ref[..., :4], axis=-1)  # fade x coverage / ID_STEP
    cov = ref[..., 4:6]
    strand = np.where(w > 0, layers.strand, -1)
    pad = lambda a: np.pad(a, [(1, 1), (1, 1)] + [(0, 0)] * (a.ndim - 2), mode="edge")  # noqa: E731
    w, cov, strand = pad(w), pad(cov), pad(strand)
    h, wd = layers.strand.shape
    taps = [(dy, dx, float(dx * (2 - abs(dy))), float(dy * (2 - abs(dx)))) for dy in (-1, 0, 1) for dx in (-1, 0, 1)
            if (dy, dx) != (0, 0)]
    at = lambda a, dy, dx: a[1 + dy:1 + dy + h, 1 + dx:1 + dx + wd]  # noqa: E731
    c = np.stack([np.stack([kx * at(w, dy, dx), ky * at(w, dy, dx)], -1) for dy, dx, kx, ky in taps])  # (8, h, w, 2)
    s = np.stack([at(strand, dy, dx) for dy, dx, _, _ in taps])
    g = sum(np.stack([kx * at(cov, dy, dx), ky * at(cov, dy, dx)]) for dy, dx, kx, ky in taps)  # (2, h, w, 2)
    total = c.sum(axis=0)
    per_strand = np.zeros((h, wd))
    for value in np.unique(s[s >= 0]):
        part = np.where((s == value)[..., None], c, 0.0).sum(axis=0)
        per_strand += np.sum(part * part, axis=-1)
    sq = (ID_CROSS * np.sum(total * total, axis=-1) + (1.0 - ID_CROSS) * per_strand + np.sum(g * g, axis=(0, -1))) / 16.0
    strength = np.sqrt(np.maximum(sq, 0.0) + 1e-12) - 1e-6
    x = np.clip((strength - threshold) / softness + 0.5, 0.0, 1.0)
    shown = np.array([[len(set(s[:, i, j][s[:, i, j] >= 0])) for j in range(wd)] for i in range(h)])
    return x * x * (3.0 - 2.0 * x), shown


def test_the_outline_is_the_strand_sobel_of_the_reference_buffer(ctx, monkeypatch):
    """The GL outline (its Sobel reads 8-bit edge texels, and takes a short cut where the taps
    show at most two strands) against the same Sobel computed in numpy from the read-back
    reference layers, with the ink's step widened so that its strength shows: every pixel, and
    the pixels where three strands or more meet in particular."""
    from diffhair.gl import renderer as gl_renderer

    monkeypatch.setattr(gl_renderer, "OUTLINE_SOFTNESS", 1.5)
    style = template("spiky")
    layout, hair, shading = build(style)
    camera = head_camera(SIZE, SIZE, head_center=style.head_center, head_radius=style.head_radius, yaw_deg=20.0)
    gl = GLRenderer(layout, SIZE, SIZE, ctx=ctx)
    layers = gl.render(hair, shading, camera)
    gl.release()
    want, shown = _strand_sobel_ink(layers, float(shading.outline_threshold), 1.5)
    x0, y0, x1, y1 = layers.stats["content_rect"]
    inside = np.zeros(want.shape, bool)
    inside[max(y0, 1):min(y1, SIZE - 1), max(x0, 1):min(x1, SIZE - 1)] = True  # the image's border: edge replication
    error = np.abs(layers.outline - want)[inside]
    assert error.max() < 0.01
    junctions = inside & (shown >= 3)
    assert junctions.sum() > 20 and np.abs(layers.outline - want)[junctions].max() < 0.01


def test_a_renderer_follows_new_tones_and_lights_from_frame_to_frame(ctx):
    """The toon ramp is uploaded again only when the tones change: a second frame with other
    colours, or only another light, draws what a fresh renderer draws."""
    import equinox as eqx
    import jax.numpy as jnp

    style = template("bob")
    layout, hair, shading = build(style)
    camera = head_camera(96, 96, head_center=style.head_center, head_radius=style.head_radius)
    recoloured = eqx.tree_at(lambda s: s.hair_colors, shading, shading.hair_colors[::-1])
    relit = eqx.tree_at(lambda s: s.light_direction, shading, jnp.asarray([-0.6, 0.3, 0.74], jnp.float32))
    gl = GLRenderer(layout, 96, 96, ctx=ctx)
    first = gl.render(hair, shading, camera).composite
    for other in (recoloured, relit, shading):
        got = gl.render(hair, other, camera).composite
        fresh = GLRenderer(layout, 96, 96, ctx=ctx)
        np.testing.assert_array_equal(got, fresh.render(hair, other, camera).composite)
        fresh.release()
        assert other is shading or np.abs(got - first).max() > 0.1
    gl.release()
