"""Drawing order (paper 3.2 and 3.4.1): far-to-near strands, the recursive relative order, and
far-to-near particles within each strand, with twisted strands split into monotone pieces.

This is discrete bookkeeping on the host (numpy), recomputed for every view; both renderers draw
in the order it returns. Gradients never flow through it.
"""

from __future__ import annotations

import heapq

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
    for i in range(1, n):
        if direction == 0:
            if abs(d[i] - d[0]) > tolerance:
                direction = 1 if d[i] > d[0] else -1
                extreme = i
            continue
        if direction * (d[i] - d[extreme]) >= 0:
            extreme = i
        elif abs(d[i] - d[extreme]) > tolerance:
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
    """Particle indices in drawing order (back to front) for an eye position."""
    pos = np.asarray(positions, dtype=np.float64)
    dist = np.linalg.norm(pos - np.asarray(eye, dtype=np.float64), axis=1)
    roots = dist[layout.first]
    strands = relative_order(strands_far_to_near(roots), layout.left, layout.right, layout.levels)
    tol = 0.05 * layout.head_radius if twist_tolerance is None else twist_tolerance
    out = []
    for s in strands:
        a, n = int(layout.first[s]), int(layout.size[s])
        if n == 0:  # a padding strand
            continue
        ds = dist[a:a + n]
        steps = np.diff(ds)
        if np.all(steps >= -1e-9) or np.all(steps <= 1e-9):  # monotone: the common, fast case
            out.append(np.arange(a + n - 1, a - 1, -1) if ds[0] <= ds[-1] else np.arange(a, a + n))
        else:
            out.append(a + merge_far_to_near(monotone_pieces(ds, tol), ds))
    return np.concatenate(out)


def merge_far_to_near(pieces: list[np.ndarray], distance: np.ndarray) -> np.ndarray:
    """Interleave a twisted strand's pieces by eye distance, each piece keeping its own order.

    Drawing the pieces one after another (the paper's suggestion taken literally) still paints
    the far end of a later piece over the near end of an earlier one where they meet at the
    turn; merging the far-to-near runs draws every particle after all farther ones.
    """
    runs = [[(-distance[i], k, i) for i in p] for k, p in enumerate(pieces)]
    return np.array([i for _, _, i in heapq.merge(*runs)], dtype=np.int64)


def split_count(layout: HairLayout, positions: np.ndarray, eye: np.ndarray, tolerance: float | None = None) -> int:
    """How many strands the current view splits as twisted."""
    dist = np.linalg.norm(np.asarray(positions) - np.asarray(eye), axis=1)
    tol = 0.05 * layout.head_radius if tolerance is None else tolerance
    return sum(len(monotone_pieces(dist[a:a + n], tol)) > 1 for a, n in zip(layout.first, layout.size) if n > 0)
