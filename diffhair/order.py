"""Drawing order (paper 3.2 and 3.4.1): far-to-near strands, the recursive relative order, and
far-to-near particles within each strand, with twisted strands split into monotone pieces.

This is discrete bookkeeping on the host (numpy), recomputed for every view; both renderers draw
in the order it returns. Gradients never flow through it.
"""

from __future__ import annotations


import numpy as np

from .model import HairLayout


def strands_far_to_near(root_distance: np.ndarray) -> np.ndarray:
    """Strand indices sorted by the eye's distance to their root, farthest first."""
    return np.argsort(-np.asarray(root_distance), kind="stable")


def relative_order(far_to_near, left, right, levels) -> list[int]:
    """The paper's ``RenderRelativeOrder``: visit strands far-to-near; before drawing a strand,
    draw (recursively) each neighbour whose relative level is lower, so higher levels end up in
    front. -1 means no neighbour."""
    drawn = np.zeros(len(levels), dtype=bool)
    order: list[int] = []

    def render(s: int) -> None:
        if drawn[s]:
            return
        # Levels fall strictly along the recursion, so it is at most three calls deep.
        for nb in (left[s], right[s]):
            if nb >= 0 and levels[nb] < levels[s]:
                render(int(nb))
        drawn[s] = True
        order.append(s)

    for s in far_to_near:
        render(int(s))
    return order


def monotone_pieces(distance: np.ndarray, tolerance: float) -> list[np.ndarray]:
    """Split a strand's particles where their eye distance turns (by more than ``tolerance``)
    and return each piece's indices far-to-near, farther pieces first.

    An untwisted strand is one piece: drawn tip first when its root is nearer than its tip (the
    paper's root list), root first otherwise (its tip list).
    """
    d = np.asarray(distance, dtype=np.float64)
    n = len(d)
    cuts = []
    direction = 0
    extreme = 0
    dl = d.tolist()  # the scan runs on Python floats: indexing numpy scalars costs several times more
    for i in range(1, n):
        if direction == 0:
            if abs(dl[i] - dl[0]) > tolerance:
                direction = 1 if dl[i] > dl[0] else -1
                extreme = i
            continue
        if direction * (dl[i] - dl[extreme]) >= 0:
            extreme = i
        elif abs(dl[i] - dl[extreme]) > tolerance:
            cuts.append(extreme)
            direction = -direction
            extreme = i
    bounds = [0] + [c + 1 for c in cuts] + [n]
    pieces = []
    for a, b in zip(bounds[:-1], bounds[1:]):
        idx = np.arange(a, b)
        if d[idx[0]] < d[idx[-1]]:  # nearer end first in index order: draw from the far end
            idx = idx[::-1]
        pieces.append(idx)
    pieces.sort(key=lambda p: -d[p].mean())
    return pieces


def draw_order(layout: HairLayout, positions: np.ndarray, eye: np.ndarray,
               twist_tolerance: float | None = None) -> np.ndarray:
    """Particle indices in drawing order (back to front) for an eye position.

    Vectorised over strands, as the real-time renderer needs it every frame: a strand whose eye
    distance never turns back by more than the tolerance is one monotone piece, drawn tip first
    or root first in one lexsort with all the others; only twisted strands take the piece-by-piece
    path (:func:`monotone_pieces`, :func:`merge_far_to_near`).
    """
    pos = np.asarray(positions, dtype=np.float64)
    dist = np.linalg.norm(pos - np.asarray(eye, dtype=np.float64), axis=1)
    first, size = np.asarray(layout.first), np.asarray(layout.size)
    strand = np.asarray(layout.strand)
    strands = relative_order(strands_far_to_near(dist[first]), layout.left, layout.right, layout.levels)
    tol = 0.05 * float(layout.head_radius) if twist_tolerance is None else twist_tolerance
    # Per strand, padded (s, p): how far the distance ever falls below its running maximum
    # (drawdown) and rises above its running minimum (drawup). If either stays within the
    # tolerance, monotone_pieces finds a single piece.
    s_count, p = layout.n_strands, int(max(size.max(), 1))
    local = np.arange(len(strand)) - first[strand]
    grid = np.full((s_count, p), np.nan)
    grid[strand, local] = dist
    filled = np.where(np.isnan(grid), grid[np.arange(s_count), np.maximum(size - 1, 0)][:, None], grid)
    drawdown = np.max(np.maximum.accumulate(filled, axis=1) - filled, axis=1)
    drawup = np.max(filled - np.minimum.accumulate(filled, axis=1), axis=1)
    twisted = (drawdown > tol) & (drawup > tol) & (size > 0)
    rank = np.empty(s_count, np.int64)
    rank[strands] = np.arange(len(strands))
    # One piece: tip first when the root is nearer (the paper's root list), else root first.
    root_nearer = dist[first] < dist[first + np.maximum(size - 1, 0)]
    key = np.where(root_nearer[strand], -local, local).astype(np.float64)
    order = np.lexsort((key, rank[strand]))
    # Each strand is one contiguous run of ``order``: rewrite the runs of the twisted ones.
    starts = np.searchsorted(rank[strand[order]], rank)
    for t in np.nonzero(twisted)[0]:
        a, n = int(first[t]), int(size[t])
        order[starts[t]:starts[t] + n] = a + merge_far_to_near(monotone_pieces(dist[a:a + n], tol), dist[a:a + n])
    return order


def merge_far_to_near(pieces: list[np.ndarray], distance: np.ndarray) -> np.ndarray:
    """Interleave a twisted strand's pieces by eye distance, each piece keeping its own order.

    Drawing the pieces one after another (the paper's suggestion taken literally) still paints
    the far end of a later piece over the near end of an earlier one where they meet at the
    turn; merging the far-to-near runs draws every particle after all farther ones.
    """
    # A merge of runs that are not quite sorted (a piece may turn back within the tolerance)
    # emits each run in blocks that start at a new running maximum of its key: the result is
    # the runs sorted by (running maximum, run, place), which heapq.merge gives too.
    idx = np.concatenate(pieces).astype(np.int64)
    key = np.concatenate([np.maximum.accumulate(-np.asarray(distance, np.float64)[p]) for p in pieces])
    run = np.repeat(np.arange(len(pieces)), [len(p) for p in pieces])
    return idx[np.lexsort((np.arange(len(idx)), run, key))]


def split_count(layout: HairLayout, positions: np.ndarray, eye: np.ndarray, tolerance: float | None = None) -> int:
    """How many strands the current view splits as twisted."""
    dist = np.linalg.norm(np.asarray(positions) - np.asarray(eye), axis=1)
    tol = 0.05 * layout.head_radius if tolerance is None else tolerance
    return sum(len(monotone_pieces(dist[a:a + n], tol)) > 1 for a, n in zip(layout.first, layout.size) if n > 0)
