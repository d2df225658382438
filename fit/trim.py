"""Tip trimming: strand lengths, tips and widths matched to the drawing at its own resolution.

The gradient fit works at a few hundred pixels, where a strand's tapering tip is thinner than a
pixel: its coverage barely registers, so tips that stray past the drawn silhouette (below the
chin, past the points of a fringe) survive the fit, and tips that stop short of it leave the
gaps between tapering points uncovered (most of all where drawn hair runs on behind clothes or a
hand and ends there bluntly), and so do tips a few pixels beside the drawn ones. At the
drawing's resolution all of these show. After the fit, each strand is tried at a few other
lengths and with its tip shifted a few pixels sideways, painted as its segment splats at the
drawing's size (as :mod:`~diffhair.fit.footprints` paints them), and the shape that matches the
drawn hair best is kept; then, the same way, a few other widths; then a second round tries the
strands that changed again, from where the first left them. A shorter strand is its old
curve's first part, a longer one its old curve drawn on straight along its tip's direction, its control points laid
again along it: the same number of points, the paper's width profile tapering to the new tip (so
the rest of the strand narrows or widens too, which the painting counts). A shifted one has its
points moved across its chord on screen, in the image plane, by a share of the shift that grows
from nothing at the root to all of it at the tip.
"""

from __future__ import annotations

import heapq
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from diffhair.camera import Camera
from diffhair.model import HairLayout, HairParams, particles_jit, width_profile
from diffhair.spline import SAMPLES_PER_SEGMENT, dense_curve

from .footprints import StrandPaint, discs, head_hits, paint_strands, strand_paintings
from .metrics import iou

#: The lengths (shares of its fitted length) a strand is tried at, shorter (only where it shows
#: hair outside the drawn silhouette) and longer; :func:`_best` takes them nearest 1 first. Not
#: shorter than half: a drawing shows where hair ends, not that half a strand is missing.
KEEP = np.linspace(0.5, 0.95, 10)
EXTEND = np.array([1.05, 1.1, 1.15, 1.2])
#: The sideways shifts (drawing pixels, either way) a strand's tip is tried at, beside the
#: lengths, the shift growing from the root by the arc-length share to each power of SWAY_RAMPS
#: (1: a turn about the root, 3: a bend of the tip): a fringe's points and the edges of side
#: locks end up a few pixels beside the drawn ones, which no length or width moves (tuned on
#: generated seeds 20 to 31: docs/fitting.md, "The trim's sideways shifts").
SWAY_PX = np.array([2.0, 4.0, 7.0, 11.0, 16.0, 24.0])
SWAY_RAMPS = (1.0, 3.0)
#: The widths (shares of its fitted width) a strand is tried at, once its length is chosen.
WIDEN = np.array([0.7, 0.8, 0.9, 1.1, 1.25])
#: No strand is cut shorter than this share of the initial style's shortest strand, nor left
#: longer than LONGEST of its longest by a trial (one already longer can only be cut under it):
#: lengths stay near the template's (SPEC 3's plausibility check allows as much).
SHORTEST = 0.85
LONGEST = 1.15
#: A change must gain at least this many pixels (drawn hair newly matched, stray hair taken away);
#: a sideways shift twice as many, since the host's painting and the renderer differ by a pixel
#: here and there: on the template's own render, shifts of 1.5 px at the very tip "gained" 4.
MIN_GAIN_PX = 4
SWAY_MIN_GAIN_PX = 8
#: Rounds of the trim: each after the first tries again only the strands the one before changed,
#: from where it left them (a cut strand shifted after all, a shift taken past SWAY_PX's largest).
ROUNDS = 2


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


def sideways(camera: Camera, points: np.ndarray) -> np.ndarray:
    """World offsets (n, 3) that move each of one strand's ``points`` (n, 3, root first) one
    pixel across the strand's chord on screen, in the image plane (at each point's own depth)."""
    rot, eye = np.asarray(camera.rotation, np.float64), np.asarray(camera.eye, np.float64)
    focal = np.asarray(camera.focal, np.float64)
    pc = (np.asarray(points, np.float64) - eye) @ rot.T
    z = np.maximum(pc[:, 2], 1e-6)
    chord = pc[-1, :2] / z[-1] * focal - pc[0, :2] / z[0] * focal
    across = np.array([-chord[1], chord[0]]) / max(float(np.linalg.norm(chord)), 1e-12)
    return z[:, None] * (across[0] / focal[0] * rot[0] + across[1] / focal[1] * rot[1])


def sway_strands(points: np.ndarray, counts: np.ndarray, camera: Camera, px: np.ndarray, ramp: np.ndarray
                 ) -> np.ndarray:
    """Control points with each strand's tip moved ``px`` pixels sideways (:func:`sideways`),
    its control point at arc-length share u of the way by ``px * u ** ramp``: the root stays.
    Strands of ``px`` 0 are returned unchanged."""
    points = np.array(points, np.float64)
    _, cum = dense_curve(points, counts, xp=np)
    for s in np.nonzero(px != 0.0)[0]:
        c = int(counts[s])
        u = cum[s, np.arange(c) * SAMPLES_PER_SEGMENT] / cum[s, -1]  # the spline meets its points there
        points[s, :c] += px[s] * u[:, None] ** ramp[s] * sideways(camera, points[s, :c])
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
          drawn: np.ndarray, need=lambda value: MIN_GAIN_PX) -> tuple[int, object, StrandPaint | None]:
    """The trial (its gain, value and painting) that gains most over ``current`` of those that
    gain the pixels they need (``need(value)``); ``trials`` are (how far it is from the strand as
    fitted, value, painting), taken nearest first so a farther change must gain more. Gain 0 and
    no painting where none does."""
    best = (0, None, None)
    for _, value, painting in sorted(trials, key=lambda trial: trial[0]):
        g = _gain(current, painting, count, drawn)
        if g > best[0] and g >= need(value):
            best = (g, value, painting)
    return best


def _greedy(trials: dict[int, list[tuple[float, object, StrandPaint]]], paint: dict[int, StrandPaint],
            count: np.ndarray, drawn: np.ndarray, need=lambda s, value: MIN_GAIN_PX) -> dict[int, object]:
    """Each strand's value among its ``trials`` (as :func:`_best` takes them), the change that
    gains most taken first, and none that gains less than ``need(strand, value)`` pixels (at least
    :data:`MIN_GAIN_PX`). A strand's gain is worked out again against the others as they stand
    before it is taken (its neighbours may since have covered what it would), and after each change taken every strand whose trials
    reach the pixels it changed is scored again and queued at its new gain: of two tips straying
    over the same pixels, the second gains only once the first is cut. ``paint`` and ``count``
    are updated to the changes taken."""
    reach = {s: _reach([paint[s]] + [p for _, _, p in tr]) for s, tr in trials.items() if tr}
    def best(s):
        return _best(trials[s], paint[s], count, drawn, lambda value: need(s, value))

    heap = [(-best(s)[0], s) for s in reach]
    heapq.heapify(heap)
    chosen = {}
    while heap and -heap[0][0] >= MIN_GAIN_PX:
        _, s = heapq.heappop(heap)
        if s in chosen:  # a stale entry of a strand already changed
            continue
        gain, value, painting = best(s)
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
                heapq.heappush(heap, (-best(n)[0], n))
    return chosen


def _paint_all(camera: Camera, positions: list[np.ndarray], widths: list[np.ndarray], head_z: np.ndarray
               ) -> list[StrandPaint]:
    """Strands of particles at ``positions`` with billboard ``widths`` (one array each), painted
    each on its own: one projection for all."""
    uv, r, z = discs(camera, np.concatenate(positions), np.concatenate(widths))
    return paint_strands(uv, r, z, np.cumsum([0] + [len(q) for q in positions]), head_z)


class TipTrims(NamedTuple):
    """What :func:`tip_cuts` chose for every strand (1, 0 and 1 where it left one alone), and
    the painted hair's IoU with the drawn hair before and after."""
    keep: np.ndarray  # share of its length kept (over 1: drawn out)
    sway_px: np.ndarray  # sideways shift of its tip, drawing pixels (sway_strands)
    sway_ramp: np.ndarray  # the shift's power of the arc-length share
    scale: np.ndarray  # share of its width
    iou_before: float
    iou_after: float


def tip_cuts(layout: HairLayout, hair: HairParams, camera: Camera, hair_mask: np.ndarray,
             min_length: float | np.ndarray = 0.0, max_length: float = np.inf, only: np.ndarray | None = None
             ) -> TipTrims:
    """Each strand's share of its length to keep (1: as it is, over 1: drawn out), then its
    tip's sideways shift and then its width, ``camera`` seeing the drawing whose hair mask is
    ``hair_mask``. The changes are taken best first, each against the others as they stand
    (:func:`_greedy`), so of two strands whose tips stray over the same pixels one is cut, then
    the other where that still gains. None is cut shorter than ``min_length`` (one for all, or
    one a strand), drawn out longer
    than ``max_length``, or drawn or shifted into the head; only strands that show hair outside
    the drawn silhouette are tried shorter. With ``only`` (a mask of strands), only those are
    tried; the others are painted as they are."""
    drawn = np.asarray(hair_mask, bool)
    head_z, _ = head_hits(layout, camera)
    parts = particles_jit(layout, hair)
    points = np.asarray(hair.points, np.float64)
    curve, cum = dense_curve(points, layout.counts, xp=np)
    t = np.asarray(layout.t)
    f = np.asarray(width_profile(t, float(layout.shift_x)))
    widths = np.asarray(hair.widths, np.float64)
    centre, radius = np.asarray(layout.head_center, np.float64), float(layout.head_radius)
    span = {s: slice(layout.first[s], layout.first[s] + layout.size[s]) for s in np.nonzero(layout.real_strands)[0]}
    paint = strand_paintings(layout, hair, camera, head_z)
    count = np.zeros(drawn.shape, np.int32)
    for p in paint.values():
        p.add_to(count, 1)
    before = iou(count > 0, drawn)
    strands = [s for s in span if only is None or only[s]]  # those tried

    def outside_head(q):
        return np.linalg.norm(q - centre, axis=1) >= radius

    kept_curves = {}

    def kept_and_side(s, k):
        """Strand ``s``'s curve cut (or drawn out) to ``k`` of its length and its one-pixel
        sideways offsets, worked out once for all the shifts tried at that length. Resampled even
        at k 1: a padded strand's samples past its tip loop out to the ghost point and back (its
        arc length is flat there), and would be shifted and laid on too."""
        if (s, k) not in kept_curves:
            kept = along_curve(curve[s], cum[s], cum[s] * k)
            kept_curves[s, k] = kept, sideways(camera, kept)
        return kept_curves[s, k]

    def shaped(s, k, px, ramp):
        """Strand ``s``'s particles cut (or drawn out) to ``k`` of its length and its tip then
        moved ``px`` sideways (as :func:`cut_strands` and :func:`sway_strands` do it to the
        control points), or None where that takes one into the head that was not there or the
        shift makes it longer than ``max_length``."""
        at = t[span[s]] * k * cum[s, -1]
        base = along_curve(curve[s], cum[s], at)
        q = base
        if px != 0.0:
            kept, side = kept_and_side(s, k)
            moved = kept + px * (cum[s] / cum[s, -1])[:, None] ** ramp * side
            length = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(moved, axis=0), axis=1))])
            if length[-1] > max(max_length, k * cum[s, -1]):  # shifted past the length cap
                return None
            q = along_curve(moved, length, t[span[s]] * length[-1])
        # What a longer strand adds, and any particle moved, stays out of the head.
        allowed = outside_head(q) | (~outside_head(base) & (t[span[s]] * k <= 1.0))
        return q if np.all(allowed) else None

    def need(s, v):  # a change of a strand's sideways shift must gain more (SWAY_MIN_GAIN_PX)
        return SWAY_MIN_GAIN_PX if v[1:3] != shape[s][1:3] else MIN_GAIN_PX

    def take(tried, distance):
        """Paint ``tried`` (strand, value, particle positions, billboard widths) in one
        projection, and the value each strand takes (:func:`_greedy`), ``distance(value)`` how
        far one is from the strand as it stands."""
        if not tried:
            return {}
        paintings = _paint_all(camera, [q for _, _, q, _ in tried], [w for _, _, _, w in tried], head_z)
        trials = {s: [] for s in strands}
        for (s, value, _, _), painting in zip(tried, paintings):
            trials[s].append((distance(value), value, painting))
        return _greedy(trials, paint, count, drawn, need)

    def change(v):  # how far a shape (share kept, sideways px, its ramp) is from the strand as fitted;
        # a bend of the tip is less of a change than a turn of the whole strand by as much
        return abs(v[0] - 1.0) + abs(v[1]) / SWAY_PX[-1] / v[2]

    lengths = {s: (list(KEEP) if np.any(paint[s].mask & ~drawn[paint[s].box]) else []) + list(EXTEND)
               for s in strands}  # shorter only where the strand shows hair outside the drawn silhouette
    floor = np.broadcast_to(np.asarray(min_length, np.float64), (layout.n_strands,))
    lengths = {s: [k for k in ks if floor[s] <= k * cum[s, -1] <= max_length] for s, ks in lengths.items()}
    sways = [(float(px), ramp) for ramp in SWAY_RAMPS for px in np.concatenate([-SWAY_PX, SWAY_PX])]
    fitted = np.asarray(parts.position, np.float64)  # on the host once, not a device slice a strand
    fitted = {s: fitted[span[s]] for s in strands}
    shape = {s: (1.0, 0.0, 1.0) for s in strands}
    position = dict(fitted)

    def trial_shapes(candidates):
        tried = []
        for s, values in candidates.items():
            for v in values:
                q = shaped(s, *v)
                if q is not None:
                    tried.append((s, v, q, widths[s] * f[span[s]]))
        return tried

    # Lengths or sideways shifts, each strand's best of either; then the other kind for the
    # strands that changed (a cut strand shifted, a shifted one cut or drawn out), every trial of
    # a pass in one projection.
    first = trial_shapes({s: [(k, 0.0, 1.0) for k in lengths[s]] + [(1.0, px, r) for px, r in sways]
                          for s in strands})
    for s, v in take(first, change).items():
        shape[s], position[s] = v, next(q for ss, vv, q, _ in first if ss == s and vv == v)
    second = trial_shapes({s: [(k, px, r) for px, r in sways] if k != 1.0 else [(kk, px, r) for kk in lengths[s]]
                           for s, (k, px, r) in shape.items() if shape[s] != (1.0, 0.0, 1.0)})
    for s, v in take(second, change).items():
        shape[s], position[s] = v, next(q for ss, vv, q, _ in second if ss == s and vv == v)

    # Widths, each strand as now chosen or (where that changed it) as fitted: a strand drawn
    # wider than it was fitted can also look longer, and is then better widened than drawn out.
    tried = []
    for s in strands:
        for v in sorted({shape[s], (1.0, 0.0, 1.0)}):
            q = position[s] if v == shape[s] else fitted[s]
            tried += [(s, (*v, w), q, w * widths[s] * f[span[s]]) for w in WIDEN]
    keep, sway_px, sway_ramp = (np.array([shape.get(s, (1.0, 0.0, 1.0))[i] for s in range(layout.n_strands)])
                                for i in range(3))
    scale = np.ones(layout.n_strands)
    for s, (k, px, ramp, w) in take(tried, lambda v: change(v) + abs(v[3] - 1.0)).items():
        keep[s], sway_px[s], sway_ramp[s], scale[s] = k, px, ramp, w
    return TipTrims(keep, sway_px, sway_ramp, scale, before, iou(count > 0, drawn))


def _shape(layout: HairLayout, hair: HairParams, camera: Camera, got: TipTrims, longest: float
           ) -> tuple[HairParams, np.ndarray]:
    """``hair`` shaped as ``got`` says, and the shares of their lengths its strands kept (as
    ``got.keep``, less where a strand came out longer than ``longest``, or than the length it
    kept where that is longer)."""
    keep = got.keep

    def shaped(keep):
        return sway_strands(cut_strands(hair.points, layout.counts, keep), layout.counts, camera, got.sway_px,
                            got.sway_ramp)

    points = shaped(keep)
    # The spline through the points laid again is as long as the curve they were laid on only
    # to within a percent or so: a strand drawn out to the cap is brought back under it. A
    # strand already longer (one grown) was tried shifted at the length kept, as its cap
    # (tip_cuts), and is held to that, not cut to the cap.
    _, before = dense_curve(np.asarray(hair.points, np.float64), layout.counts, xp=np)
    cap = np.maximum(longest, np.minimum(keep, 1.0) * before[:, -1])
    _, cum = dense_curve(points, layout.counts, xp=np)
    over = ((keep > 1.0) | (got.sway_px != 0.0)) & (cum[:, -1] > cap)  # a shift lengthens it too
    if np.any(over):
        keep = keep.copy()
        keep[over] *= 0.99 * cap[over] / cum[over, -1]
        points = shaped(keep)
    return HairParams(jnp.asarray(points, hair.points.dtype),
                      jnp.asarray(np.asarray(hair.widths, np.float64) * got.scale, hair.widths.dtype)), keep


def trim_tips(layout: HairLayout, hair: HairParams, camera: Camera, hair_mask: np.ndarray,
              initial: HairParams | None = None, rounds: int = ROUNDS) -> tuple[HairParams, dict]:
    """``hair`` with its strands' lengths, tips and widths matched to the drawing
    (:func:`tip_cuts`), seen by ``camera`` at the size of ``hair_mask`` (the drawing's), and what
    changed; no strand gets shorter than :data:`SHORTEST` of the shortest strand of ``initial``
    (the style the fit started from; default ``hair``) or longer than :data:`LONGEST` of its
    longest. Up to ``rounds`` rounds, each after the first trying again only the strands that the
    one before changed."""
    lengths = strand_lengths(layout, hair if initial is None else initial)
    shortest, longest = SHORTEST * float(lengths.min()), LONGEST * float(lengths.max())
    # A later round cuts a strand no shorter than the first may (KEEP's least of its length as
    # fitted), however the rounds' cuts compound.
    fitted = strand_lengths(layout, hair)
    floor = np.zeros(layout.n_strands)
    floor[layout.real_strands] = KEEP[0] * fitted
    floor = np.maximum(floor, shortest)
    n = layout.n_strands
    cut, drawn_out, swayed = np.zeros(n, bool), np.zeros(n, bool), np.zeros(n, bool)  # in any round
    scale, sway_px = np.ones(n), np.zeros(n)
    only, done, first, retried = None, 0, None, 0
    for _ in range(rounds):
        retried = 0 if only is None else int(np.sum(only))
        got = tip_cuts(layout, hair, camera, hair_mask, floor, longest, only)
        first = got if first is None else first
        changed = (got.keep != 1.0) | (got.sway_px != 0.0) | (got.scale != 1.0)
        if not np.any(changed):
            break
        hair, kept = _shape(layout, hair, camera, got, longest)
        cut, drawn_out, swayed = cut | (kept < 1.0), drawn_out | (kept > 1.0), swayed | (got.sway_px != 0.0)
        scale, done, only = scale * got.scale, done + 1, changed
        sway_px = np.maximum(sway_px, np.abs(got.sway_px))
    kept = strand_lengths(layout, hair) / fitted  # a shift lengthens a strand too
    info = {"strands_cut": int(np.sum(cut)), "strands_drawn_out": int(np.sum(drawn_out)),
            "length_kept_min": float(kept.min()), "length_kept_max": float(kept.max()),
            "strands_swayed": int(np.sum(swayed)), "sway_px_max": float(sway_px.max()),
            "strands_widened": int(np.sum(scale > 1.0)), "strands_narrowed": int(np.sum(scale < 1.0)),
            "rounds": done, "strands_retried": retried,
            "iou_before": first.iou_before, "iou_after": got.iou_after}
    return hair, info
