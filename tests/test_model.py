import jax.numpy as jnp
import numpy as np
import pytest

from diffhair import build
from diffhair.model import particles_jit
from diffhair.model import TIP_WIDTH, allocate_particles, find_neighbours, simplex_vertices, strand_normals, width_profile
from diffhair.spline import SAMPLES_PER_SEGMENT, dense_curve
from diffhair.style import Strand, Style
from diffhair.templates import TEMPLATES, template

from .scenes import straight_strand


def test_width_profile_hand_values():
    f = np.asarray(width_profile(jnp.array([0.0, 0.4, 1.0]), 0.2))
    # sin(0.2 pi / 1.2) = sin(pi / 6); the peak sits at t = 0.4; the tip closes.
    np.testing.assert_allclose(f, [0.5, 1.0, 0.0], atol=1e-6)


def test_normal_hand_values_face_away_from_head():
    # A strand hanging down in front of the head: T points up (towards the root), H out of the face.
    t = jnp.array([[0.0, 1.0, 0.0], [0.0, 1.0, 1.0] / np.sqrt(2.0)])
    h = jnp.array([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]])
    n = np.asarray(strand_normals(t, h))
    np.testing.assert_allclose(n[0], [0.0, 0.0, 1.0], atol=1e-6)  # = H, not the paper's -H
    np.testing.assert_allclose(n[1], np.array([0.0, -1.0, 1.0]) / np.sqrt(2.0), atol=1e-6)


def test_normal_fallback_when_tangent_parallel_to_outward():
    t = jnp.array([[0.0, 0.0, 1.0], [0.0, 0.0, 0.0]])
    h = jnp.array([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]])
    n = np.asarray(strand_normals(t, h))
    assert np.all(np.isfinite(n))
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-6)
    assert abs(n[0] @ np.array([0.0, 0.0, 1.0])) < 1e-6  # still perpendicular to T


@pytest.mark.parametrize("name", list(TEMPLATES))
def test_template_normals_point_away_from_head(name):
    layout, hair, _ = build(template(name))
    p = particles_jit(layout, hair)
    outward = np.asarray(p.position) - layout.head_center
    dots = np.sum(np.asarray(p.normal) * outward, axis=1)
    assert np.all(dots > 0)
    np.testing.assert_allclose(np.sum(np.asarray(p.normal) * np.asarray(p.tangent), 1), 0.0, atol=1e-5)


def test_catmull_rom_passes_through_control_points():
    rng = np.random.default_rng(3)
    pts = rng.normal(size=(2, 6, 3))
    pts[1, 4:] = pts[1, 3]  # second strand has 4 real points, padded with its tip
    counts = np.array([6, 4])
    curve, cum = dense_curve(jnp.asarray(pts), counts)
    curve = np.asarray(curve)
    q = SAMPLES_PER_SEGMENT
    np.testing.assert_allclose(curve[0, ::q], pts[0], atol=1e-5)
    np.testing.assert_allclose(curve[1, : 3 * q + 1: q], pts[1, :4], atol=1e-5)
    cum = np.asarray(cum)
    assert np.allclose(cum[1, 3 * q:], cum[1, 3 * q])  # padding adds no length


def test_particles_uniform_in_arc_length():
    pts = np.array([[0.0, 1.0, 1.2], [0.5, 0.6, 1.4], [0.6, 0.0, 1.3], [0.2, -0.6, 1.2], [0.0, -1.0, 1.1]])
    style = Style("one", [Strand(pts, 0.3, 1)], particles=60)
    layout, hair, _ = build(style)
    parts = particles_jit(layout, hair)
    pos = np.asarray(parts.position)
    steps = np.linalg.norm(np.diff(pos, axis=0), axis=1)
    f = np.asarray(width_profile(parts.t, 0.2))
    wide = (f[1:] >= TIP_WIDTH) & (f[:-1] >= TIP_WIDTH)
    assert wide.sum() > 30
    assert steps[wide].std() / steps[wide].mean() < 0.03  # uniform in arc length
    # Near the tip, spacing shrinks with the width so consecutive discs keep overlapping.
    tip = ~wide
    assert np.all(np.diff(steps[tip]) < 1e-6)
    radius = 0.5 * np.asarray(parts.width)[1:]
    visible = tip & (f[1:] > 0.03)
    assert visible.sum() > 5 and np.all(steps[visible] < 2.0 * radius[visible])
    np.testing.assert_allclose(pos[0], pts[0], atol=1e-5)
    np.testing.assert_allclose(pos[-1], pts[-1], atol=1e-5)


def test_coincident_control_points_give_no_nan():
    p = np.repeat([[0.2, 0.9, 1.1]], 4, axis=0)
    style = Style("degenerate", [Strand(p, 0.3, 1), Strand(straight_strand(0.4, 1.2), 0.3, 1)], particles=40)
    layout, hair, _ = build(style)
    parts = particles_jit(layout, hair)
    for leaf in parts:
        assert np.all(np.isfinite(np.asarray(leaf)))


def test_particle_allocation_is_exact_and_proportional():
    n = allocate_particles(np.array([1.0, 2.0, 3.0, 0.01]), 100)
    assert n.sum() == 100 and n[3] >= 2
    assert n[0] < n[1] < n[2]


def test_neighbours_left_right_along_a_row_of_roots():
    az = np.radians([-40, -20, 0, 20, 40])
    roots = np.stack([np.sin(az), np.full(5, 0.5), np.cos(az)], axis=1)
    left, right = find_neighbours(roots, np.zeros(3))
    assert list(right) == [1, 2, 3, 4, -1]
    assert list(left) == [-1, 0, 1, 2, 3]


def test_identity_vectors_are_equidistant():
    v = simplex_vertices()
    d = np.linalg.norm(v[:, None] - v[None], axis=-1)[~np.eye(len(v), dtype=bool)]
    np.testing.assert_allclose(d, d[0], atol=1e-9)


@pytest.mark.parametrize("name", list(TEMPLATES))
def test_templates_settled_outside_head_with_distinct_shapes(name):
    style = template(name)
    assert 30 <= len(style.strands) <= 80
    layout, hair, _ = build(style)
    assert layout.n_particles == 2000
    curve, _ = dense_curve(np.asarray(hair.points, np.float64), layout.counts, xp=np)
    dist = np.linalg.norm(curve[:, 2:] - layout.head_center, axis=-1)
    assert dist.min() >= layout.head_radius * (1 - 1e-3)


def test_build_settles_strands_that_enter_the_head_and_leaves_others_alone():
    through = np.array([[0.0, 1.0, 0.05], [0.0, 0.3, 0.6], [0.0, -0.4, 0.7], [0.0, -1.1, 0.3]])
    outside = straight_strand(0.5, 1.3)
    style = Style("x", [Strand(through, 0.3, 1), Strand(outside, 0.3, 1)], particles=60)
    layout, hair, _ = build(style)
    pts = np.asarray(hair.points, np.float64)
    curve, _ = dense_curve(pts, layout.counts, xp=np)
    assert np.linalg.norm(curve[0, 2:], axis=-1).min() >= 1.0 - 1e-3
    np.testing.assert_allclose(pts[0, 0], through[0], atol=1e-6)  # the root stays pinned
    np.testing.assert_allclose(pts[1], outside, atol=1e-6)
    raw, _ = dense_curve(np.stack([through, through]), np.array([4, 4]), xp=np)
    assert np.linalg.norm(raw[0], axis=-1).min() < 0.9  # it really went through the head


def test_strand_identities_equal_the_pair_by_pair_reference():
    """The k-d tree closeness gives the same colouring as comparing every pair of strands, on
    every template and on a crowded random model."""
    from diffhair.model import _dense_points, assign_identities, find_neighbours
    from .reference import reference_identities

    rng = np.random.default_rng(3)
    styles = [template(n) for n in TEMPLATES]
    base = template("long")
    styles.append(base.replace(strands=[Strand(np.asarray(s.points) + rng.normal(0, 0.02, 3), s.width, s.level)
                                        for s in base.strands * 3]))
    for style in styles:
        dense = _dense_points(style)
        widths = np.array([s.width for s in style.strands])
        roots = np.array([np.asarray(s.points)[0] for s in style.strands])
        left, right = find_neighbours(roots, np.asarray(style.head_center))
        np.testing.assert_array_equal(assign_identities(dense, widths, left, right),
                                      reference_identities(dense, widths, left, right))
