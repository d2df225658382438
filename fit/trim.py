"""Tip trimming: cut back strand tips that the drawing does not show.

The gradient fit works at a few hundred pixels, where a strand's tapering tip is thinner than a
pixel: its coverage barely registers, so tips that stray past the drawn silhouette (below the
chin, past the points of a fringe) survive the fit. At the drawing's resolution they show. After
the fit, each strand that shows hair outside the drawn silhouette is tried at a few shorter
lengths, painted as its segment splats at the drawing's size (as
:mod:`~diffhair.fit.footprints` paints them), and the length that matches the drawn hair best is
kept. A shorter strand is its old curve's first part, its control points laid again along it:
the same number of points, the same shape, the paper's width profile tapering to the new tip
(so the kept part narrows too, which the painting counts).
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from diffhair.camera import Camera
from diffhair.model import HairLayout, HairParams, particles_jit, width_profile
from diffhair.spline import dense_curve

from .footprints import StrandPaint, discs, head_hits
from .metrics import iou

#: The lengths (shares of its fitted length) a strand is tried at: a drawing shows where hair
#: ends, not that half a strand is missing.
KEEP = np.linspace(0.5, 0.95, 10)
#: No strand is cut shorter than this share of the initial style's shortest strand: lengths stay
#: near the template's (SPEC 3's plausibility check allows as much).
SHORTEST = 0.85
#: A cut must gain at least this many pixels (drawn hair newly matched, stray hair taken away).
MIN_GAIN_PX = 4


def cut_strands(points: np.ndarray, counts: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """Control points of the strands cut to ``keep`` of their length: each strand's real points
    laid evenly in arc length along the kept part of its spline (padding points repeat the tip);
    uncut strands are returned unchanged."""
    points = np.array(points, np.float64)
    curve, cum = dense_curve(points, counts, xp=np)
    for s in np.nonzero(keep < 1.0)[0]:
        c = int(counts[s])
        at = np.linspace(0.0, cum[s, -1] * keep[s], c)
        points[s, :c] = np.stack([np.interp(at, cum[s], curve[s, :, k]) for k in range(3)], axis=1)
        points[s, c:] = points[s, c - 1]
    return points


def _gain(old: StrandPaint, new: StrandPaint, count: np.ndarray, drawn: np.ndarray) -> int:
    """Pixels matched better with ``new`` in place of ``old`` (a strand's paintings), the other
    strands' coverage being ``count`` less the old one."""
    y0, x0 = min(old.y0, new.y0), min(old.x0, new.x0)
    y1 = max(old.box[0].stop, new.box[0].stop)
    x1 = max(old.box[1].stop, new.box[1].stop)
    box = (slice(y0, y1), slice(x0, x1))
    was = np.zeros((y1 - y0, x1 - x0), bool)
    now = np.zeros_like(was)
    was[old.box[0].start - y0:old.box[0].stop - y0, old.box[1].start - x0:old.box[1].stop - x0] = old.mask
    now[new.box[0].start - y0:new.box[0].stop - y0, new.box[1].start - x0:new.box[1].stop - x0] = new.mask
    others = count[box] - was > 0
    before, after = others | was, others | now
    hair = drawn[box]
    return int(np.sum((after == hair) & (before != hair)) - np.sum((after != hair) & (before == hair)))


def strand_lengths(layout: HairLayout, hair: HairParams) -> np.ndarray:
    """Arc length of each real strand."""
    _, cum = dense_curve(np.asarray(hair.points, np.float64), layout.counts, xp=np)
    return cum[layout.real_strands, -1]


def tip_cuts(layout: HairLayout, hair: HairParams, camera: Camera, hair_mask: np.ndarray,
             min_length: float = 0.0) -> tuple[np.ndarray, float, float]:
    """Each strand's share of its length to keep (1: uncut), ``camera`` seeing the drawing whose
    hair mask is ``hair_mask``, and the painted hair's IoU with the mask before and after.
    Strands are taken one by one, each against the others as they stand, so two strands whose
    tips stray over the same pixels are cut in turn; none is cut shorter than ``min_length``."""
    drawn = np.asarray(hair_mask, bool)
    head_z, _ = head_hits(layout, camera)
    parts = particles_jit(layout, hair)
    uv, r, z = discs(camera, parts.position, parts.width)
    points = np.asarray(hair.points, np.float64)
    curve, cum = dense_curve(points, layout.counts, xp=np)
    t = np.asarray(layout.t)
    f = np.asarray(width_profile(t, float(layout.shift_x)))
    strands = list(np.nonzero(layout.real_strands)[0])
    span = {s: slice(layout.first[s], layout.first[s] + layout.size[s]) for s in strands}
    paint = {s: StrandPaint(uv[span[s]], r[span[s]], z[span[s]], head_z) for s in strands}
    count = np.zeros(drawn.shape, np.int32)
    for s in strands:
        paint[s].add_to(count, 1)
    before = iou(count > 0, drawn)
    # Every strand that shows hair outside the drawn silhouette, at every trial length: its
    # particles at the same fractions of a shorter stretch of its curve (one projection for all).
    tried = [s for s in strands if np.any(paint[s].mask & ~drawn[paint[s].box])]
    widths = np.asarray(hair.widths, np.float64)
    pos, width = [], []
    for s in tried:
        at = t[span[s]][None, :] * KEEP[:, None] * cum[s, -1]
        pos.append(np.stack([np.interp(at, cum[s], curve[s, :, k]) for k in range(3)], axis=-1).reshape(-1, 3))
        width.append(np.tile(widths[s] * f[span[s]], len(KEEP)))
    c_uv, c_r, c_z = discs(camera, np.concatenate(pos), np.concatenate(width)) if tried else (None,) * 3
    keep = np.ones(layout.n_strands)
    start = 0
    for s in tried:
        n = layout.size[s]
        best, best_gain = None, MIN_GAIN_PX - 1
        for i in range(len(KEEP) - 1, -1, -1):  # longest first: a shorter cut must gain more
            if KEEP[i] * cum[s, -1] < min_length:
                break
            part = slice(start + i * n, start + (i + 1) * n)
            cut = StrandPaint(c_uv[part], c_r[part], c_z[part], head_z)
            g = _gain(paint[s], cut, count, drawn)
            if g > best_gain:
                best, best_gain = (i, cut), g
        start += n * len(KEEP)
        if best is not None:
            keep[s] = KEEP[best[0]]
            paint[s].add_to(count, -1)
            paint[s] = best[1]
            paint[s].add_to(count, 1)
    return keep, before, iou(count > 0, drawn)


def trim_tips(layout: HairLayout, hair: HairParams, camera: Camera, hair_mask: np.ndarray,
              initial: HairParams | None = None) -> tuple[HairParams, dict]:
    """``hair`` with the tips the drawing does not show cut back (:func:`tip_cuts`), seen by
    ``camera`` at the size of ``hair_mask`` (the drawing's), and what was cut; no strand gets
    shorter than :data:`SHORTEST` of the shortest strand of ``initial`` (the style the fit
    started from; default ``hair``)."""
    min_length = SHORTEST * float(strand_lengths(layout, hair if initial is None else initial).min())
    keep, before, after = tip_cuts(layout, hair, camera, hair_mask, min_length)
    info = {"strands_cut": int(np.sum(keep < 1.0)), "length_kept_min": float(keep.min()),
            "iou_before": before, "iou_after": after}
    if info["strands_cut"]:
        hair = HairParams(jnp.asarray(cut_strands(hair.points, layout.counts, keep), hair.points.dtype),
                          hair.widths)
    return hair, info
