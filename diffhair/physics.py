"""Spring-mass strands with head collision (paper 3.1.1), used to settle a model at
initialisation: gravity, stretch (kept exact by follow-the-leader), bending stiffness, pinned
roots, and a sphere the control points may not enter.

Position-based, vectorised over strands in numpy: a template of 80 strands settles in a few
milliseconds.
"""

from __future__ import annotations

import numpy as np

from .body import as_capsules, clearance, push_out_of_capsules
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
    counts = np.asarray(counts)
    # Only strands still inside move, so only their splines are looked at again.
    active = np.arange(len(p))
    for _ in range(iterations):
        curve, _ = dense_curve(p[active], counts[active], xp=np)
        dist = np.linalg.norm(np.asarray(curve) - center, axis=-1)
        # The root's own neighbourhood may sit on the scalp; only later samples must clear it.
        inside = (dist[:, 2:] < radius * (1.0 - 1e-4)).any(axis=1)
        if not inside.any():
            break
        active = active[inside]
        grow[active] *= 1.5
        q = p[active]
        for _ in range(4):
            q = push_out(q, center, radius * (1.0 + grow[active]))
            q = keep_lengths(q, rest[active])
        p[active] = q
    return p


# ----------------------------------------------------------------------------- animation


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation matrix about a unit axis (Rodrigues)."""
    x, y, z = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    k = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return np.eye(3) + np.sin(angle) * k + (1.0 - np.cos(angle)) * (k @ k)


class HeadPose:
    """Where the head is at one moment: a rotation about its rest centre, then a translation."""

    def __init__(self, rotation: np.ndarray | None = None, translation=(0.0, 0.0, 0.0)):
        self.rotation = np.eye(3) if rotation is None else np.asarray(rotation, dtype=np.float64)
        self.translation = np.asarray(translation, dtype=np.float64)

    def apply(self, points: np.ndarray, center: np.ndarray) -> np.ndarray:
        return center + self.translation + (np.asarray(points) - center) @ self.rotation.T


#: Head motion presets (SPEC 5, ``diffhair animate --motion``): each maps a phase in [0, 1) of
#: one loop to a head pose and a wind acceleration (head radii per second squared).
MOTIONS = ("sway", "nod", "turn", "wind")


def motion(name: str, phase: float, radius: float) -> tuple[HeadPose, np.ndarray]:
    w = 2.0 * np.pi * phase
    still = np.zeros(3)
    if name == "sway":  # side to side, 0.35 radii
        return HeadPose(translation=(0.35 * radius * np.sin(w), 0.0, 0.0)), still
    if name == "nod":  # pitch about the ear axis, 18 degrees
        return HeadPose(_rotation(np.array([1.0, 0.0, 0.0]), np.radians(18.0) * np.sin(w))), still
    if name == "turn":  # yaw, 35 degrees each way
        return HeadPose(_rotation(np.array([0.0, 1.0, 0.0]), np.radians(35.0) * np.sin(w))), still
    if name == "wind":  # still head, gusts from the left
        gust = 0.6 + 0.4 * np.sin(w) + 0.15 * np.sin(3.0 * w + 1.0)
        return HeadPose(), np.array([6.0 * gust, 0.5 * np.sin(2.0 * w), 0.0]) * radius
    raise ValueError(f"unknown motion {name!r} (choose from {', '.join(MOTIONS)})")


class HairSimulation:
    """Spring-mass strands for animation (paper 3.1.1): the particles of each strand form a
    chain with stretch springs (kept at their rest lengths by follow-the-leader with the
    velocity correction of Mueller et al. 2012), bending springs (between every second
    particle), a shape spring towards the styled rest pose that weakens towards the tip (toon
    hair keeps its style), gravity, damping, wind, roots pinned to the moving head, and
    collision with the head sphere and the body's capsules (the neck and shoulders, which stay
    where they are while the head moves).

    The rest pose is the style's, which already hangs under gravity: only the change of gravity
    in the head's frame (when the head tilts) and the head's own motion move the hair.
    """

    def __init__(self, positions: np.ndarray, first: np.ndarray, size: np.ndarray, t: np.ndarray,
                 center, radius: float, *, damping: float = 4.0, bending: float = 0.3,
                 shape: float = 0.15, gravity: float = 9.8, margin: float = 0.02, body=()):
        first, size = np.asarray(first), np.asarray(size)
        keep = size > 0
        self.first, self.size = first[keep], size[keep]
        s, p = len(self.first), int(self.size.max())
        self.valid = np.arange(p)[None, :] < self.size[:, None]
        self.index = np.where(self.valid, self.first[:, None] + np.arange(p)[None, :], 0)
        self.n_particles = len(positions)
        x = np.asarray(positions, dtype=np.float64)[self.index]
        # Padding past a strand's tip repeats the tip: zero-length springs that never move it.
        x = np.where(self.valid[..., None], x, x[np.arange(s), self.size - 1][:, None])
        self.center = np.asarray(center, dtype=np.float64)
        self.radius = float(radius)
        self.rest_pose = x.copy()
        self.rest = np.linalg.norm(np.diff(x, axis=1), axis=-1)
        self.rest2 = np.linalg.norm(x[:, 2:] - x[:, :-2], axis=-1)
        tt = np.asarray(t, dtype=np.float64)[self.index]
        self.shape_k = shape * (1.0 - tt) ** 2 + 0.02 * shape
        self.damping, self.bending, self.gravity = damping, bending, gravity
        # Collide with the head grown by ``margin``, but never push a particle past where the
        # style itself puts it: the rest pose is collision-free, so standing still is rest.
        rest_clearance = np.linalg.norm(x - self.center, axis=-1)
        self.collide = np.clip(rest_clearance, self.radius, self.radius * (1.0 + margin))[..., None]
        # The same for the capsules; a particle the style puts inside one may stay that deep.
        self.body = as_capsules(body)
        self.body_reach = np.minimum(clearance(x, self.body), self.body[:, 6] * (1.0 + margin))
        self.x, self.v = x, np.zeros_like(x)
        self.pose = HeadPose()

    def head_center(self) -> np.ndarray:
        return self.center + self.pose.translation

    def step(self, dt: float, pose: HeadPose, wind=(0.0, 0.0, 0.0), substeps: int = 4) -> None:
        """Advance by ``dt`` seconds to the head ``pose`` (interpolated over the substeps)."""
        start = self.pose
        for k in range(1, substeps + 1):
            a = k / substeps
            rot = _blend_rotation(start.rotation, pose.rotation, a)
            self._substep(dt / substeps, HeadPose(rot, (1 - a) * start.translation + a * pose.translation),
                          np.asarray(wind, dtype=np.float64))
        self.pose = pose

    def _substep(self, h: float, pose: HeadPose, wind: np.ndarray) -> None:
        down = np.array([0.0, -1.0, 0.0])
        # Gravity relative to the pose the style hangs in, plus wind (not on the roots).
        accel = self.gravity * (down - pose.rotation @ down) * self.radius + wind
        x0 = self.x
        target = pose.apply(self.rest_pose, self.center)
        x = x0 + self.v * h * max(0.0, 1.0 - self.damping * h) + accel * h * h
        x += self.shape_k[..., None] * (target - x)
        # Bending: every second particle pulled to its rest distance.
        d = x[:, 2:] - x[:, :-2]
        n = np.linalg.norm(d, axis=-1, keepdims=True)
        corr = self.bending * 0.5 * (1.0 - self.rest2[..., None] / np.maximum(n, 1e-12)) * d
        x[:, 2:] -= corr
        x[:, :-2] += corr
        x[:, 0] = target[:, 0]  # pinned roots
        c = pose.translation + self.center
        rel = x[:, 1:] - c
        dist = np.linalg.norm(rel, axis=-1, keepdims=True)
        inside = dist < self.collide[:, 1:]
        x[:, 1:] = np.where(inside, c + rel / np.maximum(dist, 1e-12) * self.collide[:, 1:], x[:, 1:])
        if len(self.body):
            x[:, 1:] = push_out_of_capsules(x[:, 1:], self.body, self.body_reach[:, 1:])
        before = x.copy()
        x = keep_lengths(x, self.rest)
        # Follow-the-leader moves each particle, not its leader: give that correction back to
        # the leader's velocity (Mueller et al. 2012), which keeps the chain from stiffening.
        fix = np.zeros_like(x)
        fix[:, :-1] = -(x[:, 1:] - before[:, 1:])
        self.v = (x - x0) / h + 0.9 * fix / h
        self.v[:, 0] = 0.0
        self.x = x

    def positions(self) -> np.ndarray:
        """Particle positions (n, 3) in the layout's order."""
        out = np.zeros((self.n_particles, 3))
        out[self.index[self.valid]] = self.x[self.valid]
        return out

    def segment_lengths(self) -> tuple[np.ndarray, np.ndarray]:
        """Current and rest length of every real spring segment."""
        now = np.linalg.norm(np.diff(self.x, axis=1), axis=-1)
        real = self.valid[:, 1:]
        return now[real], self.rest[real]


def _blend_rotation(a: np.ndarray, b: np.ndarray, w: float) -> np.ndarray:
    """A rotation between ``a`` and ``b`` (a + w (b - a), re-orthonormalised: small steps)."""
    m = (1.0 - w) * a + w * b
    u, _, vt = np.linalg.svd(m)
    return u @ vt
