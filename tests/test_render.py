import jax
import jax.numpy as jnp
import numpy as np
import pytest

from diffhair import Style, build, head_camera
from diffhair.render import Renderer, Sharpness, render_layers
from diffhair.render.outline import edge_strength, sobel
from diffhair.render.shade import toon_ramp
from diffhair.style import Strand

from .scenes import straight_strand

SIZE = 96


def _crossing(levels, near):
    """Two strands crossing in an X in front of the face; ``near`` is the one nearer the eye."""
    a = np.array([[-0.5, 0.9, 1.3], [0.0, 0.3, 1.3], [0.5, -0.3, 1.3]])
    b = np.array([[0.5, 0.9, 1.3], [0.0, 0.3, 1.3], [-0.5, -0.3, 1.3]])
    (a if near == 0 else b)[:, 2] += 0.4
    return Style("x", [Strand(a, 0.35, levels[0]), Strand(b, 0.35, levels[1])], particles=80)


def _id_at_crossing(style):
    layout, hair, shading = build(style)
    camera = head_camera(SIZE, SIZE)
    layers = Renderer(layout, SIZE, SIZE)(hair, shading, camera)
    uv, _ = camera.project(jnp.array([[0.0, 0.3, 1.3 + 0.2]]))
    x, y = np.asarray(uv[0]).astype(int)
    ref = np.asarray(layers.reference)[y - 1:y + 2, x - 1:x + 2, :4].mean(axis=(0, 1))
    ids = layout.ids / np.linalg.norm(layout.ids[0] - layout.ids[1])
    return [float(ref @ v / (np.linalg.norm(ref) * np.linalg.norm(v))) for v in ids]


def test_nearer_strand_is_on_top_at_a_crossing():
    for near in (0, 1):
        cos = _id_at_crossing(_crossing((1, 1), near))
        assert cos[near] > 0.95 and cos[1 - near] < 0.0


def test_relative_level_puts_a_farther_front_strand_on_top():
    # Strand 1 is farther but 'front' (level 2) and strand 0 its 'back' (level 0) neighbour:
    # RenderRelativeOrder draws 0 first, so 1 covers it.
    style = _crossing((0, 2), near=0)
    layout, _, _ = build(style)
    assert layout.left[1] == 0 or layout.right[1] == 0
    cos = _id_at_crossing(style)
    assert cos[1] > 0.95


def _sobel_reference(img):
    h, w, c = img.shape
    p = np.pad(img, ((1, 1), (1, 1), (0, 0)), mode="edge")
    kx = np.array([[-1, 0, 1], [-2, 0, 2], [-1, 0, 1]], float) / 4.0
    gx = np.zeros_like(img)
    gy = np.zeros_like(img)
    for i in range(h):
        for j in range(w):
            win = p[i:i + 3, j:j + 3]
            gx[i, j] = np.einsum("ab,abc->c", kx, win)
            gy[i, j] = np.einsum("ab,abc->c", kx.T, win)
    return gx, gy


def test_sobel_matches_loop_reference():
    img = np.random.default_rng(0).uniform(size=(12, 9, 3))
    gx, gy = sobel(jnp.asarray(np.moveaxis(img, -1, 0)))
    rx, ry = _sobel_reference(img)
    np.testing.assert_allclose(np.moveaxis(np.asarray(gx), 0, -1), rx, atol=1e-6)
    np.testing.assert_allclose(np.moveaxis(np.asarray(gy), 0, -1), ry, atol=1e-6)
    step = np.zeros((1, 8, 8))
    step[:, :, 4:] = 1.0
    assert float(edge_strength(jnp.asarray(step)).max()) == pytest.approx(1.0, abs=1e-5)  # unit step -> 1


def test_toon_ramp_gives_flat_tones():
    colors = jnp.array([[0.1, 0.1, 0.1], [0.5, 0.5, 0.5], [0.9, 0.9, 0.9]])
    out = np.asarray(toon_ramp(jnp.array([-0.8, 0.2, 0.9]), jnp.array([0.0, 0.5]), colors, 1e-3))
    np.testing.assert_allclose(out, np.asarray(colors), atol=1e-6)


def test_diffuse_has_clean_tone_regions_not_particle_bands(long_model):
    style, layout, hair, shading = long_model
    layers = Renderer(layout, 128, 128)(hair, shading, head_camera(128, 128))
    diffuse = np.asarray(layers.diffuse)[np.asarray(layers.coverage) > 0.99]
    tones = np.asarray(shading.hair_colors)
    nearest = np.min(np.linalg.norm(diffuse[:, None] - tones[None], axis=-1), axis=1)
    assert np.mean(nearest < 0.02) > 0.93  # almost every hair pixel is exactly one of the tones


def test_layers_are_well_formed_and_degenerate_strands_render(long_model):
    pts = np.repeat([[0.1, 1.05, 0.3]], 5, axis=0)  # all points coincident
    style = Style("deg", [Strand(pts, 0.3, 1), Strand(straight_strand(0.3, 1.2), 0.3, 2)], particles=60)
    layout, hair, shading = build(style)
    camera = head_camera(64, 64)
    renderer = Renderer(layout, 64, 64)
    layers = renderer(hair, shading, camera)
    for name in ("composite", "hair", "coverage", "outline", "highlight", "diffuse"):
        img = np.asarray(getattr(layers, name))
        assert np.all(np.isfinite(img)), name
        assert img.min() >= -1e-6 and img.max() <= 1 + 1e-6, name
    assert layers.composite.shape == (64, 64, 4) and layers.outline.shape == (64, 64)
    order = renderer.order(hair, camera)

    def loss(h):
        out = render_layers(layout, renderer.config, h, shading, camera, Sharpness.soft(), order)
        return jnp.sum(out.composite) + jnp.sum(out.outline) + jnp.sum(out.highlight)

    grads = jax.jit(jax.grad(loss))(hair)  # one program: eager autodiff would compile every op alone
    assert np.all(np.isfinite(np.asarray(grads.points))) and np.all(np.isfinite(np.asarray(grads.widths)))


def test_outline_on_the_silhouette(long_model):
    style, layout, hair, shading = long_model
    layers = Renderer(layout, 128, 128)(hair, shading, head_camera(128, 128))
    cov = np.asarray(layers.coverage) > 0.5
    ink = np.asarray(layers.outline) > 0.5
    edge = cov ^ np.roll(cov, 1, axis=1)
    assert ink[edge].mean() > 0.8  # the hair's outer boundary is inked
    assert ink.mean() < 0.2  # and most of the image is not
