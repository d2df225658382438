"""Tip trimming: strand lengths and widths matched to the drawing at its own resolution.

The gradient fit works at a few hundred pixels, where a strand's tapering tip is thinner than a
pixel: its coverage barely registers, so tips that stray past the drawn silhouette (below the
chin, past the points of a fringe) survive the fit, and tips that stop short of it leave the
gaps between tapering points uncovered (most of all where drawn hair runs on behind clothes or a
hand and ends there bluntly). At the drawing's resolution both show. After the fit, each strand
is tried at a few other lengths, painted as its segment splats at the drawing's size (as
:mod:`~diffhair.fit.footprints` paints them), and the length that matches the drawn hair best is
kept; then, the same way, a few other widths. A shorter strand is its old curve's first part, a
longer one its old curve drawn on straight along its tip's direction, its control points laid
again along it: the same number of points, the paper's width profile tapering to the new tip (so
the rest of the strand narrows or widens too, which the painting counts).
"""

from __future__ import annotations

import heapq

import jax.numpy as jnp
import numpy as np

from diffhair.camera import Camera
from diffhair.model import HairLayout, HairParams, particles_jit, width_profile
from diffhair.spline import dense_curve

from .footprints import StrandPaint, discs, head_hits
from .metrics import iou

#: The lengths (shares of its fitted length) a strand is tried at, shorter (only where it shows
#: hair outside the drawn silhouette) and longer; :func:`_best` takes them nearest 1 first. Not
#: shorter than half: a drawing shows where hair ends, not that half a strand is missing.
KEEP = np.linspace(0.5, 0.95, 10)
EXTEND = np.array([1.05, 1.1, 1.15, 1.2])
#: The widths (shares of its fitted width) a strand is tried at, once its length is chosen.
WIDEN = np.array([0.7, 0.8, 0.9, 1.1, 1.25])
#: No strand is cut shorter than this share of the initial style's shortest strand, nor left
#: longer than LONGEST of its longest by a trial (one already longer can only be cut under it):
#: lengths stay near the template's (SPEC 3's plausibility check allows as much).
SHORTEST = 0.85
LONGEST = 1.15
#: A change must gain at least this many pixels (drawn hair newly matched, stray hair taken away).
MIN_GAIN_PX = 4


def _tip_direction(curve: np.ndarray, cum: np.ndarray) -> np.ndarray:
    """Unit direction of one strand's dense curve over its last twentieth."""
    back = np.array([np.interp(0.95 * cum[-1], cum, curve[:, k]) for k in range(3)])
    d = curve[-1] - back
    return d / max(float(np.linalg.norm(d)), 1e-12)


def along_curve(curve: np.ndarray, cum: np.ndarray, at: np.ndarray) -> np.ndarray:
    """Points at arc lengths ``at`` (any shape) along one strand's dense curve (samples, 3) of
    cumulative lengths ``cum``; past its end, on along the straight line of its tip."""
    pts = np.stack([np.interp(at, cum, curve[:, k]) for k in range(3)], axis=-1)
    over = at > cum[-1]
    if np.any(over):
        pts[over] = curve[-1] + (at[over] - cum[-1])[:, None] * _tip_direction(curve, cum)
    return pts


def cut_strands(points: np.ndarray, counts: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """Control points of the strands cut (or drawn out) to ``keep`` of their length: each
    strand's real points laid evenly in arc length along the kept part of its spline, drawn on
    along its tip's direction where ``keep`` is over 1 (padding points repeat the tip); strands
    of ``keep`` 1 are returned unchanged."""
    points = np.array(points, np.float64)
    curve, cum = dense_curve(points, counts, xp=np)
    for s in np.nonzero(keep != 1.0)[0]:
        c = int(counts[s])
        points[s, :c] = along_curve(curve[s], cum[s], np.linspace(0.0, cum[s, -1] * keep[s], c))
        points[s, c:] = points[s, c - 1]
    return points


def _reach(paintings) -> tuple[int, int, int, int]:
    """The box (y0, x0, y1, x1) that holds every one of ``paintings``."""
    return (min(p.box[0].start for p in paintings), min(p.box[1].start for p in paintings),
            max(p.box[0].stop for p in paintings), max(p.box[1].stop for p in paintings))


def _meet(a: tuple[int, int, int, int], b: tuple[int, int, int, int]) -> bool:
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


def _gain(old: StrandPaint, new: StrandPaint, count: np.ndarray, drawn: np.ndarray) -> int:
    """Pixels matched better with ``new`` in place of ``old`` (a strand's paintings), the other
    strands' coverage being ``count`` less the old one."""
    y0, x0, y1, x1 = _reach([old, new])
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


def _best(trials: list[tuple[float, object, StrandPaint]], current: StrandPaint, count: np.ndarray,
          drawn: np.ndarray) -> tuple[int, object, StrandPaint | None]:
    """The trial (its gain, value and painting) that gains most over ``current``; ``trials`` are
    (how far it is from the strand as fitted, value, painting), taken nearest first so a farther
    change must gain more. Gain 0 and no painting where none gains."""
    best = (0, None, None)
    for _, value, painting in sorted(trials, key=lambda trial: trial[0]):
        g = _gain(current, painting, count, drawn)
        if g > best[0]:
            best = (g, value, painting)
    return best


def _greedy(trials: dict[int, list[tuple[float, object, StrandPaint]]], paint: dict[int, StrandPaint],
            count: np.ndarray, drawn: np.ndarray) -> dict[int, object]:
    """Each strand's value among its ``trials`` (as :func:`_best` takes them), the change that
    gains most taken first, and none that gains under :data:`MIN_GAIN_PX`. A strand's gain is
    worked out again against the others as they stand before it is taken (its neighbours may
    since have covered what it would), and after each change taken every strand whose trials
    reach the pixels it changed is scored again and queued at its new gain: of two tips straying
    over the same pixels, the second gains only once the first is cut. ``paint`` and ``count``
    are updated to the changes taken."""
    reach = {s: _reach([paint[s]] + [p for _, _, p in tr]) for s, tr in trials.items() if tr}
    heap = [(-_best(trials[s], paint[s], count, drawn)[0], s) for s in reach]
    heapq.heapify(heap)
    chosen = {}
    while heap and -heap[0][0] >= MIN_GAIN_PX:
        _, s = heapq.heappop(heap)
        if s in chosen:  # a stale entry of a strand already changed
            continue
        gain, value, painting = _best(trials[s], paint[s], count, drawn)
        if heap and gain < -heap[0][0]:
            heapq.heappush(heap, (-gain, s))  # no longer the best: back in line at its gain now
            continue
        if gain < MIN_GAIN_PX:
            continue
        changed = _reach([paint[s], painting])
        paint[s].add_to(count, -1)
        paint[s] = painting
        paint[s].add_to(count, 1)
        chosen[s] = value
        for n, box in reach.items():
            if n not in chosen and _meet(box, changed):
                heapq.heappush(heap, (-_best(trials[n], paint[n], count, drawn)[0], n))
    return chosen


def _paint_all(camera: Camera, positions: list[np.ndarray], widths: list[np.ndarray], head_z: np.ndarray
               ) -> list[StrandPaint]:
    """Strands of particles at ``positions`` with billboard ``widths`` (one array each), painted
    each on its own: one projection for all."""
    uv, r, z = discs(camera, np.concatenate(positions), np.concatenate(widths))
    ends = np.cumsum([0] + [len(q) for q in positions])
    return [StrandPaint(uv[a:b], r[a:b], z[a:b], head_z) for a, b in zip(ends[:-1], ends[1:])]


def tip_cuts(layout: HairLayout, hair: HairParams, camera: Camera, hair_mask: np.ndarray,
             min_length: float = 0.0, max_length: float = np.inf
             ) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Each strand's share of its length to keep (1: as it is, over 1: drawn out) and then of
    its width, ``camera`` seeing the drawing whose hair mask is ``hair_mask``, and the painted
    hair's IoU with the mask before and after. The changes are taken best first, each against the
    others as they stand (:func:`_greedy`), so of two strands whose tips stray over the same
    pixels one is cut, then the other where that still gains. None is cut
    shorter than ``min_length``, or drawn out longer than ``max_length`` or into the head; only
    strands that show hair outside the drawn silhouette are tried shorter."""
    drawn = np.asarray(hair_mask, bool)
    head_z, _ = head_hits(layout, camera)
    parts = particles_jit(layout, hair)
    uv, r, z = discs(camera, parts.position, parts.width)
    points = np.asarray(hair.points, np.float64)
    curve, cum = dense_curve(points, layout.counts, xp=np)
    t = np.asarray(layout.t)
    f = np.asarray(width_profile(t, float(layout.shift_x)))
    widths = np.asarray(hair.widths, np.float64)
    centre, radius = np.asarray(layout.head_center, np.float64), float(layout.head_radius)
    strands = list(np.nonzero(layout.real_strands)[0])
    span = {s: slice(layout.first[s], layout.first[s] + layout.size[s]) for s in strands}
    paint = {s: StrandPaint(uv[span[s]], r[span[s]], z[span[s]], head_z) for s in strands}
    count = np.zeros(drawn.shape, np.int32)
    for s in strands:
        paint[s].add_to(count, 1)
    before = iou(count > 0, drawn)

    # Lengths: each strand's particles at the same fractions of a shorter or longer stretch of its
    # curve, every trial of every strand in one projection.
    tried = []  # (strand, share of its length, particle positions)
    for s in strands:
        shows_stray = np.any(paint[s].mask & ~drawn[paint[s].box])
        for k in (list(KEEP) if shows_stray else []) + list(EXTEND):
            if not min_length <= k * cum[s, -1] <= max_length:
                continue
            q = along_curve(curve[s], cum[s], t[span[s]] * k * cum[s, -1])
            added = t[span[s]] * k > 1.0  # what a longer strand adds must not enter the head
            if np.all(np.linalg.norm(q[added] - centre, axis=1) >= radius):
                tried.append((s, k, q))
    keep = np.ones(layout.n_strands)
    position = {s: np.asarray(parts.position[span[s]], np.float64) for s in strands}  # at the chosen length
    if tried:
        paintings = _paint_all(camera, [q for _, _, q in tried], [widths[s] * f[span[s]] for s, _, _ in tried],
                               head_z)
        trials = {s: [] for s in strands}
        for (s, k, _), painting in zip(tried, paintings):
            trials[s].append((abs(k - 1.0), k, painting))
        for s, k in _greedy(trials, paint, count, drawn).items():
            keep[s] = k
            position[s] = next(q for ss, kk, q in tried if ss == s and kk == k)

    # Widths, each strand at its chosen length or (where that changed) at its own: a strand drawn
    # wider than it was fitted can also look longer, and is then better widened than drawn out.
    scale = np.ones(layout.n_strands)
    fitted = {s: np.asarray(parts.position[span[s]], np.float64) for s in strands}
    tried = [(s, k, w) for s in strands for k in sorted({keep[s], 1.0}) for w in WIDEN]
    paintings = _paint_all(camera, [position[s] if k == keep[s] else fitted[s] for s, k, _ in tried],
                           [w * widths[s] * f[span[s]] for s, _, w in tried], head_z)
    trials = {s: [] for s in strands}
    for (s, k, w), painting in zip(tried, paintings):
        trials[s].append((abs(k - 1.0) + abs(w - 1.0), (k, w), painting))
    for s, (k, w) in _greedy(trials, paint, count, drawn).items():
        keep[s], scale[s] = k, w
    return keep, scale, before, iou(count > 0, drawn)


def trim_tips(layout: HairLayout, hair: HairParams, camera: Camera, hair_mask: np.ndarray,
              initial: HairParams | None = None) -> tuple[HairParams, dict]:
    """``hair`` with its strands' lengths and widths matched to the drawing (:func:`tip_cuts`),
    seen by ``camera`` at the size of ``hair_mask`` (the drawing's), and what changed; no strand
    gets shorter than :data:`SHORTEST` of the shortest strand of ``initial`` (the style the fit
    started from; default ``hair``) or longer than :data:`LONGEST` of its longest."""
    lengths = strand_lengths(layout, hair if initial is None else initial)
    longest = LONGEST * float(lengths.max())
    keep, scale, before, after = tip_cuts(layout, hair, camera, hair_mask, SHORTEST * float(lengths.min()), longest)
    if np.any(keep != 1.0) or np.any(scale != 1.0):
        points = cut_strands(hair.points, layout.counts, keep)
        # The spline through the points laid again is as long as the curve they were laid on only
        # to within a percent or so: a strand drawn out to the cap is brought back under it.
        _, cum = dense_curve(points, layout.counts, xp=np)
        over = (keep > 1.0) & (cum[:, -1] > longest)
        if np.any(over):
            keep[over] *= 0.99 * longest / cum[over, -1]
            points = cut_strands(hair.points, layout.counts, keep)
        hair = HairParams(jnp.asarray(points, hair.points.dtype),
                          jnp.asarray(np.asarray(hair.widths, np.float64) * scale, hair.widths.dtype))
    info = {"strands_cut": int(np.sum(keep < 1.0)), "strands_drawn_out": int(np.sum(keep > 1.0)),
            "length_kept_min": float(keep.min()), "length_kept_max": float(keep.max()),
            "strands_widened": int(np.sum(scale > 1.0)), "strands_narrowed": int(np.sum(scale < 1.0)),
            "iou_before": before, "iou_after": after}
    return hair, info
