"""Loss terms and regularisers (SPEC 3): small pure functions of rendered layers, target maps and
parameters. Every image term is a mean over pixels, so weights do not depend on image size."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from diffhair.model import HairLayout, HairParams
from diffhair.spline import dense_curve

#: Distances (working pixels) beyond which the distance-weighted terms stop growing.
FAR_PX = 16.0


def coverage_loss(coverage, hair_level, hair_dt):
    """Hair where the drawing has hair: squared difference from the (pyramid-level) mask, plus
    a pull on hair outside the mask that grows with its distance from it."""
    stray = coverage * jnp.minimum(hair_dt, FAR_PX) / FAR_PX
    return jnp.mean((coverage - hair_level) ** 2) + jnp.mean(stray)


def outline_loss(ink, line_dt):
    """Rendered ink away from the drawing's lines: mean distance of ink to the nearest line
    (a one-sided chamfer, normalised by the amount of ink)."""
    d = jnp.minimum(line_dt, FAR_PX) / FAR_PX
    return jnp.sum(ink * d) / (jnp.sum(ink) + 1.0)


def tone_loss(diffuse, coverage, tone, tone_mask):
    """The toon tones of the hair against the drawing's cel colours, where the drawing shows
    plain hair (not highlight, not lines)."""
    err = jnp.sum((diffuse - tone) ** 2, axis=-1) * coverage * tone_mask
    return jnp.sum(err) / (jnp.sum(tone_mask) + 1.0)


def highlight_loss(highlight, target_level):
    """Highlight where the drawing's highlight is: one minus their Dice overlap. (A squared
    difference was tried with it: where the two do not overlap yet, it is lowered most by
    switching the highlight off, and fits lost their highlights.)"""
    inter = jnp.sum(highlight * target_level)
    return 1.0 - 2.0 * inter / (jnp.sum(highlight) + jnp.sum(target_level) + 1.0)


# ----------------------------------------------------------------------------- regularisers


def _real_segments(layout: HairLayout, c: int):
    counts = jnp.asarray(layout.counts)[:, None]
    seg = jnp.arange(c - 1)[None, :] < counts - 1
    return (seg & (jnp.asarray(layout.size)[:, None] > 0)).astype(jnp.float32)


def smoothness(hair: HairParams, hair0: HairParams, layout: HairLayout):
    """Bending away from the initial strands: squared change of second differences."""
    d2 = lambda p: p[:, 2:] - 2.0 * p[:, 1:-1] + p[:, :-2]  # noqa: E731
    real = _real_segments(layout, hair.points.shape[1])
    mask = real[:, 1:] * real[:, :-1]
    err = jnp.sum((d2(hair.points) - d2(hair0.points)) ** 2, axis=-1)
    return jnp.sum(err * mask) / (jnp.sum(mask) + 1.0)


def length_change(hair: HairParams, hair0: HairParams, layout: HairLayout):
    """Relative change of each segment's length (hair does not stretch)."""
    seg = lambda p: jnp.sqrt(jnp.sum((p[:, 1:] - p[:, :-1]) ** 2, axis=-1) + 1e-12)  # noqa: E731
    l0 = seg(hair0.points)
    real = _real_segments(layout, hair.points.shape[1]) * (l0 > 1e-6)
    rel = (seg(hair.points) - l0) / jnp.maximum(l0, 1e-6)
    return jnp.sum(rel**2 * real) / (jnp.sum(real) + 1.0)


def head_penetration(hair: HairParams, layout: HairLayout, margin: float = 0.02):
    """Squared depth of the spline inside the head sphere (grown by ``margin`` radii)."""
    curve, _ = dense_curve(hair.points, layout.counts)
    center = jnp.asarray(layout.head_center, curve.dtype)
    r = jnp.asarray(layout.head_radius, curve.dtype) * (1.0 + margin)
    dist = jnp.sqrt(jnp.sum((curve - center) ** 2, axis=-1) + 1e-12)
    inside = jnp.maximum(r - dist, 0.0) * (jnp.asarray(layout.size)[:, None] > 0)
    return jnp.mean(inside**2) / (r * r)


def depth_change(hair: HairParams, hair0: HairParams, view_axis):
    """Motion along the view axis, which one drawing cannot see: kept small so that the model
    stays plausible from other angles."""
    along = (hair.points - hair0.points) @ view_axis
    return jnp.mean(along**2)


def straying(hair: HairParams, hair0: HairParams):
    """A weak pull back to the initial control points (keeps unseen strands where they were)."""
    return jnp.mean(jnp.sum((hair.points - hair0.points) ** 2, axis=-1))


def plausibility(points: np.ndarray, counts: np.ndarray, head_center, head_radius) -> dict:
    """Host-side checks of a model's 3D shape (SPEC 3): spline samples inside the head (past
    the root's own), and each
    strand's length and total turning (radians)."""
    curve, cum = dense_curve(np.asarray(points, np.float64), np.asarray(counts), xp=np)
    dist = np.linalg.norm(curve - np.asarray(head_center), axis=-1)
    # As in the settle: the root sits on the scalp, so its first samples may touch the sphere.
    inside = dist[:, 2:] < float(head_radius) * (1.0 - 1e-3)
    return {"inside_head": int(np.sum(inside)), "length": cum[:, -1],
            "turning": strand_turning(curve)}


def strand_turning(curve: np.ndarray) -> np.ndarray:
    """Total turning (radians) of each strand's dense curve (s, d, 3): the sum of the angles
    between consecutive steps; steps of no length (past the tip) turn nothing. The angle is
    the atan2 of the steps' cross and dot products, exact where an arccos of their cosine is
    not (nearly straight steps, the many small angles of a smooth curve)."""
    steps = curve[:, 1:] - curve[:, :-1]
    a, b = steps[:, :-1], steps[:, 1:]
    sine = np.linalg.norm(np.cross(a, b), axis=-1)
    ok = (np.sum(a * a, axis=-1) > 1e-18) & (np.sum(b * b, axis=-1) > 1e-18)
    return np.where(ok, np.arctan2(sine, np.sum(a * b, axis=-1)), 0.0).sum(axis=1)


#: How much more a fitted strand may turn in all (radians) than the most curved strand of the
#: style it started from (SPEC 3: curvature near the template's); the plausibility test of the
#: example fits has asked for this since the first fits.
TURN_SLACK = 1.0


def limit_turning(points: np.ndarray, initial: np.ndarray, counts: np.ndarray, real: np.ndarray) -> tuple[np.ndarray, list[int]]:
    """Strands that turn more than the starting style allows, unbent towards their initial shape.

    One view does not show a strand's bends in depth, so Adam can leave a lock hooked or folded
    on itself where the drawing shows only its outline, and that is what a turned view shows.
    A real strand may turn at most :data:`TURN_SLACK` more than the most curved real strand of
    ``initial`` (or than its own initial shape, if that turns more); past it, its shape about
    its root is blended back towards the initial one, as little as that takes (bisection on the
    blend). The roots stay where they are. Returns the points and the strands unbent."""
    points = np.array(points, np.float64)
    initial = np.asarray(initial, np.float64)
    counts = np.asarray(counts)

    def turning(p, rows):
        return plausibility(p, counts[rows], np.zeros(3), 0.0)["turning"]

    all_rows = np.flatnonzero(real)
    start = turning(initial[all_rows], all_rows)
    limit = np.maximum(start.max(initial=0.0) + TURN_SLACK, start)
    over = all_rows[turning(points[all_rows], all_rows) > limit]
    if not len(over):
        return points, []
    limit = limit[np.searchsorted(all_rows, over)]
    root, root0 = points[over, :1], initial[over, :1]
    shape, shape0 = points[over] - root, initial[over] - root0
    lo, hi = np.zeros(len(over)), np.ones(len(over))  # blend of the fitted shape: lo passes, hi does not
    for _ in range(12):
        mid = 0.5 * (lo + hi)
        ok = turning(root + shape0 + mid[:, None, None] * (shape - shape0), over) <= limit
        lo, hi = np.where(ok, mid, lo), np.where(ok, hi, mid)
    points[over] = root + shape0 + lo[:, None, None] * (shape - shape0)
    return points, [int(i) for i in over]
