"""Spring-mass strands with head collision (paper 3.1.1), used to settle a model at
initialisation: gravity, stretch (kept exact by follow-the-leader), bending stiffness, pinned
roots, and a sphere the control points may not enter.

Position-based, vectorised over strands in numpy: a template of 80 strands settles in a few
milliseconds.
"""

from __future__ import annotations

import numpy as np

from .spline import dense_curve


def _normalize(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(n, 1e-12)


def keep_lengths(p: np.ndarray, rest: np.ndarray) -> np.ndarray:
    """Follow-the-leader: walk from the root, putting each point at its rest distance from the
    previous one (the stretch springs at infinite stiffness)."""
    p = p.copy()
    for i in range(1, p.shape[1]):
        d = p[:, i] - p[:, i - 1]
        n = np.linalg.norm(d, axis=-1, keepdims=True)
        fallback = p[:, i - 1] - p[:, max(i - 2, 0)]
        d = np.where(n > 1e-9, d, fallback)
        p[:, i] = p[:, i - 1] + _normalize(d) * rest[:, i - 1, None]
    return p


def push_out(p: np.ndarray, center: np.ndarray, radius) -> np.ndarray:
    """Project points (all but the pinned roots) onto the sphere where they are inside it."""
    rel = p[:, 1:] - center
    dist = np.linalg.norm(rel, axis=-1, keepdims=True)
    r = np.broadcast_to(np.asarray(radius, dtype=np.float64).reshape(-1, 1, 1), dist.shape)
    safe = np.where(dist > 1e-9, rel, np.array([0.0, 0.0, 1.0]))
    out = p.copy()
    out[:, 1:] = np.where(dist < r, center + _normalize(safe) * r, p[:, 1:])
    return out


def drape(roots: np.ndarray, directions: np.ndarray, lengths: np.ndarray, n_points: int, *,
          stiffness: np.ndarray | float, gravity: float, center, radius: np.ndarray | float,
          iterations: int = 120) -> np.ndarray:
    """Grow strands from their roots along ``directions`` and let them settle under gravity with
    bending stiffness in [0, 1] (1 keeps them straight) against the head sphere."""
    roots = np.asarray(roots, dtype=np.float64)
    s = len(roots)
    seg = np.asarray(lengths, dtype=np.float64) / (n_points - 1)
    rest = np.repeat(seg[:, None], n_points - 1, axis=1)
    k = np.broadcast_to(np.asarray(stiffness, dtype=np.float64), (s,))[:, None, None]
    dirs = _normalize(np.asarray(directions, dtype=np.float64))
    steps = np.arange(n_points)[None, :, None] * seg[:, None, None]
    p = roots[:, None] + dirs[:, None] * steps
    center = np.asarray(center, dtype=np.float64)
    down = np.array([0.0, -1.0, 0.0])
    for _ in range(iterations):
        p[:, 1:] += gravity * 0.2 * down * seg[:, None, None]
        # Bending: pull each point towards the straight continuation of the segment before it.
        prev_dir = np.concatenate([dirs[:, None], _normalize(p[:, 1:-1] - p[:, :-2])], axis=1)
        target = p[:, :-1] + prev_dir * rest[..., None]
        p[:, 1:] += k * 0.3 * (target - p[:, 1:])
        p = keep_lengths(p, rest)
        p = push_out(p, center, radius)
    return keep_lengths(p, rest)


def settle(points: np.ndarray, counts: np.ndarray, center, radius: float, *, margin: float = 0.03,
           iterations: int = 40) -> np.ndarray:
    """Move control points (padded (s, c, 3), ``counts`` real per strand) until the whole spline,
    not only the control points, lies outside the head sphere; roots stay pinned and segment
    lengths are kept. Returns the new points; strands already outside are unchanged."""
    p = np.asarray(points, dtype=np.float64).copy()
    center = np.asarray(center, dtype=np.float64)
    rest = np.linalg.norm(np.diff(p, axis=1), axis=-1)
    grow = np.full(len(p), margin)
    for _ in range(iterations):
        curve, _ = dense_curve(p, counts, xp=np)
        dist = np.linalg.norm(np.asarray(curve) - center, axis=-1)
        # The root's own neighbourhood may sit on the scalp; only later samples must clear it.
        inside = (dist[:, 2:] < radius * (1.0 - 1e-4)).any(axis=1)
        if not inside.any():
            break
        grow[inside] *= 1.5
        q = p[inside]
        for _ in range(4):
            q = push_out(q, center, radius * (1.0 + grow[inside]))
            q = keep_lengths(q, rest[inside])
        p[inside] = q
    return p
