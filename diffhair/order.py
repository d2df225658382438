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


def draw_order(layout: HairLayout, positions: np.ndarray, eye: np.ndarray) -> np.ndarray:
    """Particle indices in drawing order (back to front) for an eye position: strands in the
    relative order, and each strand's particles far to near.

    For an untwisted strand far to near is simply tip first (the paper's root list) or root
    first (its tip list). A twisted strand is split where its eye distance turns
    (:func:`monotone_pieces`, the paper's suggestion) and its pieces interleaved far to near, so
    that no particle is drawn before a farther one of its strand; drawing the pieces one after
    another instead would still paint the far end of a later piece over the near end of an
    earlier one where they meet. Both cases are one sort by eye distance within each strand,
    which is how this is computed: vectorised, for every view, in a fraction of a millisecond.
    """
    pos = np.asarray(positions, dtype=np.float64)
    dist = np.linalg.norm(pos - np.asarray(eye, dtype=np.float64), axis=1)
    first = np.asarray(layout.first)
    strands = relative_order(strands_far_to_near(dist[first]), layout.left, layout.right, layout.levels)
    rank = np.empty(layout.n_strands, np.int64)
    rank[strands] = np.arange(len(strands))
    # Padding strands have no particles, so they never appear; lexsort's last key is primary.
    return np.lexsort((-dist, rank[np.asarray(layout.strand)]))


def split_count(layout: HairLayout, positions: np.ndarray, eye: np.ndarray, tolerance: float | None = None) -> int:
    """How many strands the current view splits as twisted."""
    dist = np.linalg.norm(np.asarray(positions) - np.asarray(eye), axis=1)
    tol = 0.05 * layout.head_radius if tolerance is None else tolerance
    return sum(len(monotone_pieces(dist[a:a + n], tol)) > 1 for a, n in zip(layout.first, layout.size) if n > 0)
