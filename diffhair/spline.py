"""Catmull-Rom strands (paper 3.1.1): control points -> dense curve -> particles uniform in arc length.

Strands of one model are padded to the same number of control points C; ``counts[s]`` says how
many are real. Segments past a strand's last real point are masked out of the arc length, so
padding never changes the curve.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

#: Dense samples per Catmull-Rom segment used to measure arc length.
SAMPLES_PER_SEGMENT = 8


def catmull_rom_segment(p0, p1, p2, p3, tau):
    """Uniform Catmull-Rom between p1 (tau=0) and p2 (tau=1); broadcasts over leading axes."""
    t2, t3 = tau * tau, tau * tau * tau
    return 0.5 * ((2.0 * p1) + (-p0 + p2) * tau + (2.0 * p0 - 5.0 * p1 + 4.0 * p2 - p3) * t2
                  + (-p0 + 3.0 * p1 - 3.0 * p2 + p3) * t3)


def extend_with_ghosts(points: Float[Array, "s c 3"], counts, xp=jnp) -> Float[Array, "s c+2 3"]:
    """Add the mirrored end points p_0 = 2 p_1 - p_2 and p_{n+1} = 2 p_n - p_{n-1} so the curve
    passes through every control point, root and tip included."""
    s = np.arange(points.shape[0])
    counts = xp.asarray(counts)
    root_ghost = 2.0 * points[:, 0] - points[:, 1]
    tip_ghost = 2.0 * points[s, counts - 1] - points[s, counts - 2]
    ext = xp.concatenate([root_ghost[:, None], points, points[:, -1:]], axis=1)
    at_ghost = np.arange(ext.shape[1])[None, :] == (counts + 1)[:, None]
    return xp.where(at_ghost[..., None], tip_ghost[:, None], ext)


def dense_curve(points: Float[Array, "s c 3"], counts, samples: int = SAMPLES_PER_SEGMENT,
                xp=jnp) -> tuple[Float[Array, "s d 3"], Float[Array, "s d"]]:
    """Dense samples of every strand's spline and their cumulative arc length (flat past the
    tip). ``xp`` is jax.numpy (differentiable) or numpy (host-side building)."""
    c = points.shape[1]
    ext = extend_with_ghosts(points, counts, xp)
    tau = (np.arange(samples) / samples).astype(points.dtype)
    seg = np.arange(c - 1)
    p0, p1, p2, p3 = (ext[:, seg + k, None, :] for k in range(4))
    curve = catmull_rom_segment(p0, p1, p2, p3, tau[None, None, :, None])  # (s, c-1, q, 3)
    curve = curve.reshape(points.shape[0], -1, 3)
    s = np.arange(points.shape[0])
    counts = xp.asarray(counts)
    tip = points[s, counts - 1]
    curve = xp.concatenate([curve, tip[:, None]], axis=1)
    # A step is real while its segment index is below counts - 1.
    step_segment = np.arange(curve.shape[1] - 1) // samples
    real = (step_segment[None, :] < (counts[:, None] - 1)).astype(points.dtype)
    steps = curve[:, 1:] - curve[:, :-1]
    step_len = _safe_norm(steps, xp) * real
    cum = xp.concatenate([xp.zeros_like(step_len[:, :1]), xp.cumsum(step_len, axis=1)], axis=1)
    return curve, cum


def resample_by_arc_length(curve: Float[Array, "s d 3"], cum: Float[Array, "s d"],
                           strand: Int[np.ndarray, "n"], t: Float[np.ndarray, "n"]) -> Float[Array, "n 3"]:
    """Positions at arc-length fractions ``t`` along strands ``strand`` (piecewise-linear in the
    dense curve, differentiable in the control points)."""
    total = cum[:, -1]
    strand = jnp.asarray(strand)
    target = total[strand] * jnp.asarray(t, dtype=cum.dtype)
    rows = cum[strand]  # (n, d)
    hi = jnp.sum(rows < target[:, None], axis=1)  # first index with cum >= target
    hi = jnp.clip(hi, 1, cum.shape[1] - 1)
    lo = hi - 1
    c0 = jnp.take_along_axis(rows, lo[:, None], 1)[:, 0]
    c1 = jnp.take_along_axis(rows, hi[:, None], 1)[:, 0]
    span = c1 - c0
    w = jnp.where(span > 1e-12, (target - c0) / jnp.where(span > 1e-12, span, 1.0), 0.0)
    w = jnp.clip(w, 0.0, 1.0)[:, None]
    return curve[strand, lo] * (1.0 - w) + curve[strand, hi] * w


def _safe_norm(x, xp=jnp):
    sq = xp.sum(x * x, axis=-1)
    ok = sq > 1e-20
    return xp.where(ok, xp.sqrt(xp.where(ok, sq, 1.0)), 0.0)
