"""Locks that look drawn: smooth outlines at any width (no bead chains, no balloons), tone
boundaries that run smoothly across a lock, every strand boundary inked, highlights made only of
strips, stable tones on radial strands. Both renderers, at 512 x 512 where the eye would judge."""

from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest
from scipy import ndimage

from diffhair import Style, build, head_camera, template
from diffhair.model import particles_jit
from diffhair.constants import ID_STEP
from diffhair.fit.metrics import bead_count, curve_bend
from diffhair.gl import GLRenderer, headless_context
from diffhair.model import strand_normals
from diffhair.render import Renderer, Sharpness
from diffhair.render.highlight import Groups, link_groups
from diffhair.style import Shading, Strand, Tones, load_style
from diffhair.templates import TEMPLATES

from .test_highlight import three_strands

FITS = Path(__file__).resolve().parents[1] / "docs" / "images" / "fits"
WIDTHS = (1.0, 2.5, 0.4)


@pytest.fixture(scope="module")
def ctx():
    return headless_context()


def scaled(style: Style, k: float) -> Style:
    return style.replace(strands=[Strand(s.points, s.width * k, s.level) for s in style.strands])


def _gl(ctx, style, size=512, **view):
    layout, hair, shading = build(style)
    camera = head_camera(size, size, head_center=style.head_center, head_radius=style.head_radius, **view)
    gl = GLRenderer(layout, size, size, ctx=ctx)
    try:
        return layout, gl.render(hair, shading, camera)
    finally:
        gl.release()


@pytest.mark.parametrize("width", WIDTHS)
@pytest.mark.parametrize("name", list(TEMPLATES) + ["fit:bob", "fit:long", "fit:swept"])
def test_outlines_are_smooth_envelopes_not_bead_chains(ctx, name, width):
    """A lock's outline is the smooth envelope of its particles at every width: the paper's
    round billboards outline a thin lock as a string of beads (147 on long at 0.4 x width)."""
    style = load_style(FITS / f"{name[4:]}.style.json") if name.startswith("fit:") else template(name)
    _, layers = _gl(ctx, scaled(style, width), yaw_deg=15.0)
    assert bead_count(layers.outline) <= 5


def test_jax_outlines_have_no_beads_at_any_width():
    base = template("long")
    styles = [scaled(base, k) for k in (0.4, 2.5)]
    models = [build(s) for s in styles]
    camera = head_camera(512, 512, head_center=base.head_center, head_radius=base.head_radius, yaw_deg=15.0)
    renderer = Renderer(models[0][0], 512, 512)
    renderer.plan_views([(h, sh, camera) for _, h, sh in models], Sharpness.hard())
    for style, (layout, hair, shading) in zip(styles, models):
        layers = Renderer(layout, 512, 512, config=renderer.config)(hair, shading, camera, Sharpness.hard())
        assert bead_count(np.asarray(layers.outline)) <= 5


def test_wide_sparse_locks_are_smooth_tapered_shapes_not_balloons(ctx):
    """A wide lock with few particles (a fit that widens strands makes them so) still reads as
    one tapered lock: its outline has no notches between particles (round billboards spaced
    more than their radius make a string of balloons), and it narrows to the tip."""
    strand = np.stack([np.zeros(6), np.linspace(0.9, -1.1, 6), np.full(6, 1.4)], axis=1)
    style = Style("one", [Strand(strand, 0.5, 1)], particles=10)
    _, layers = _gl(ctx, style, size=256)
    hair = layers.coverage > 0.5
    notches = ndimage.binary_closing(hair, structure=np.ones((9, 9)), border_value=0) & ~hair
    assert notches.sum() < 0.005 * hair.sum()
    rows = np.nonzero(hair.any(axis=1))[0]
    width = hair.sum(axis=1)
    assert width[rows[-1] - (rows[-1] - rows[0]) // 12] < 0.35 * width.max()


def _wide_lit_strand() -> Style:
    """One wide lock bulging towards the eye, lit from the side and above, so N.L crosses the
    ramp's threshold along it."""
    s = np.linspace(0.0, 1.0, 7)
    pts = np.stack([0.15 * np.sin(2.5 * s), 0.95 - 1.5 * s, 1.2 + 0.45 * np.sin(np.pi * s)], axis=1)
    shading = Shading(light_direction=(0.8, 0.9, 0.35), hair_tones=Tones([0.35], [(0.2, 0.2, 0.5), (0.5, 0.5, 0.9)]))
    return Style("wide", [Strand(pts, 0.7, 1)], particles=60, shading=shading)


def _tone_boundary(layers) -> np.ndarray:
    diffuse, coverage, ink = (np.asarray(x) for x in (layers.diffuse, layers.coverage, layers.outline))
    light = diffuse.mean(axis=-1) > 0.45
    inside = ndimage.binary_erosion(coverage > 0.99, iterations=3) & ~ndimage.binary_dilation(ink > 0.5, iterations=2)
    edge = (light ^ np.roll(light, 1, 0)) | (light ^ np.roll(light, 1, 1))
    return edge & inside


def test_tone_boundaries_run_straight_across_a_lock_in_both_renderers(ctx):
    """N.L is interpolated per pixel along each splat, so the tone boundary across a lock is a
    straight cut, not the arc of the topmost billboard's edge (the paper's figure 10: 2.1 px of
    bow with one N.L a billboard)."""
    style = _wide_lit_strand()
    layout, hair, shading = build(style)
    camera = head_camera(256, 256)
    for layers in (Renderer(layout, 256, 256)(hair, shading, camera, Sharpness.hard()),
                   _gl(ctx, style, size=256)[1]):
        boundary = _tone_boundary(layers)
        assert boundary.sum() > 25  # the boundary crosses the lock
        assert curve_bend(boundary) < 0.8


def _strands_of_one_colour() -> Style:
    """Two locks crossing in an X on screen, apart in depth and not neighbours (a third strand's
    root lies between theirs): the identity colouring gives them one colour."""
    s = np.linspace(0.0, 1.0, 4)[:, None]
    a = np.array([-0.7, 0.95, 1.1]) + s * np.array([1.0, -1.4, 0.0])  # they cross 70 % down
    b = np.array([0.7, 0.95, 2.9]) + s * np.array([-1.0, -1.4, 0.0])
    c = np.array([[0.0, 0.98, 2.0], [0.0, 1.25, 1.95], [0.0, 1.5, 1.9]])
    return Style("x", [Strand(a, 0.4, 1), Strand(c, 0.08, 1), Strand(b, 0.4, 1)], particles=120)


@pytest.mark.parametrize("yaw", [-5.0, 0.0, 5.0])
def test_every_pair_of_strands_that_meet_is_inked(ctx, yaw):
    """Two strands of one identity colour that meet on screen (outside the root fade) get a
    line between them in both renderers, from every side (they had none: the Sobel filter saw one
    colour)."""
    style = _strands_of_one_colour()
    layout, hair, shading = build(style)
    assert np.allclose(layout.ids[0], layout.ids[2]) and not np.allclose(layout.ids[0], layout.ids[1])
    camera = head_camera(256, 256, yaw_deg=yaw)
    for layers in (Renderer(layout, 256, 256)(hair, shading, camera, Sharpness.hard()),
                   _gl(ctx, style, size=256, yaw_deg=yaw)[1]):
        strand, ink = np.asarray(layers.strand), np.asarray(layers.outline) > 0.5
        fade = np.linalg.norm(np.asarray(layers.reference)[..., :4], axis=-1) * ID_STEP  # g(t) x coverage
        meet = np.zeros_like(ink)
        for axis in (0, 1):
            other = np.roll(strand, 1, axis)
            meet |= ((strand == 0) & (other == 2)) | ((strand == 2) & (other == 0))
        meet &= ndimage.maximum_filter(fade, size=3) > 0.5  # outside the root fade
        assert meet.sum() > 10  # they do meet on screen
        assert ndimage.binary_dilation(ink)[meet].mean() > 0.95


def test_the_highlight_layer_has_no_lone_marks():
    """A merged point that links to no neighbour's point is not drawn: one strand alone, or
    strands too far apart to link, show no highlight (they showed lone zigzag diamonds)."""
    size = 160
    camera = head_camera(size, size)
    for style in (three_strands(link_distance=0.01),
                  Style("one", three_strands().strands[1:2], particles=60, specular_ratio=0.5,
                        shading=three_strands().shading)):
        layout, hair, shading = build(style)
        layers = Renderer(layout, size, size)(hair, shading, camera)
        assert int(layers.stats["groups"]) >= 1  # there are highlight points
        assert float(np.asarray(layers.highlight).max()) < 1e-3
    # Linked as before: one strip across the three strands.
    layout, hair, shading = build(three_strands())
    assert float(np.asarray(Renderer(layout, size, size)(hair, shading, camera).highlight).max()) > 0.9


def test_a_point_alone_links_to_its_left_neighbours_free_point():
    """Neighbours are found per strand and need not be mutual: a point whose right neighbour has
    no point within reach, and which no point links to, is linked from its left neighbour's
    nearest free point, so a strip can still reach it."""
    class Layout:  # strands 0 -> 1 on the right; strand 2's left neighbour is 1, nobody's right is 2
        right = np.array([1, -1, -1])
        left = np.array([-1, 0, 1])

    position = jnp.array([[0.0, 0.0, 1.0], [0.3, 0.0, 1.0], [0.6, 0.0, 1.0], [0.0, 0.0, 0.0]])
    groups = Groups(position=position, tip_direction=jnp.zeros((4, 3)), strength=jnp.ones(4),
                    count=jnp.array([1, 1, 1, 0]), strand=jnp.array([0, 1, 2, -1]),
                    valid=jnp.array([True, True, True, False]), dropped=jnp.int32(0), marked=jnp.zeros(4, bool))
    links = link_groups(Layout, groups, 0.5)
    assert list(np.asarray(links.succ)) == [1, 2, -1, -1]
    assert list(np.asarray(links.length)[:3]) == [3, 3, 3]


def test_radial_strands_have_stable_normals():
    """A strand leaving the scalp straight out has T parallel to H, where T x H is float32
    rounding noise: the normal must not follow it (tones speckled on spikes)."""
    directions = np.array([[0.3, 1.0, 0.4], [-0.7, 0.5, 0.6], [0.1, 0.2, 1.0], [0.9, -0.2, 0.3]])
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    strands = [Strand(d[None] * np.linspace(1.0, 1.8, 5)[:, None], 0.2, 1) for d in directions]
    style = Style("spikes", strands, particles=120)
    layout, hair, _ = build(style)
    parts = particles_jit(layout, hair)
    normal, strand = np.asarray(parts.normal), np.asarray(layout.strand)
    same = strand[1:] == strand[:-1]
    cos = np.sum(normal[1:] * normal[:-1], axis=1)[same]
    assert cos.min() > np.cos(np.radians(2.0))
    # The same perpendicular for T exactly along H, and continuous as T leaves H.
    t = jnp.asarray([[0.0, 1.0, 0.0]], jnp.float32)
    tilted = jnp.asarray([[np.sin(1e-4), np.cos(1e-4), 0.0]], jnp.float32)
    assert float(jnp.sum(strand_normals(t, t) * strand_normals(tilted, t))) > 0.999


def radial_spikes(style: Style) -> Style:
    """``style`` with every strand made a straight spike out of the head from its root, as long
    as the strand was."""
    center = np.asarray(style.head_center)
    strands = []
    for s in style.strands:
        p = np.asarray(s.points)
        out = (p[0] - center) / np.linalg.norm(p[0] - center)
        length = np.linalg.norm(np.diff(p, axis=0), axis=1).sum()
        strands.append(Strand(p[0] + out * np.linspace(0.0, length, len(p))[:, None], s.width, s.level))
    return style.replace(strands=strands)


def test_spiky_tones_are_stable_along_radial_spikes():
    """The spiky template with its strands straight out of the scalp: N.L changes smoothly from
    particle to particle along each spike (it flipped from one particle to the next)."""
    style = radial_spikes(template("spiky"))
    layout, hair, shading = build(style)
    parts = particles_jit(layout, hair)
    ndotl = np.asarray(parts.normal @ shading.light_direction)
    strand = np.asarray(layout.strand)
    same = (strand[2:] == strand[1:-1]) & (strand[1:-1] == strand[:-2])
    bump = np.abs(ndotl[1:-1] - 0.5 * (ndotl[2:] + ndotl[:-2]))[same]
    assert bump.max() < 0.05
