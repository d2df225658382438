"""Hair as a skinned mesh on chains of joints, for spring-bone physics in avatar apps and engines.

Every strand (or, under a bone budget, every clump of neighbouring strands) gets one chain of
joints from its root to its tip, each joint the parent of the next; the chain's first joint is
a child of the head bone, and its last is the end joint, so the last segment swings too. A
ribbon vertex at arc-length fraction t follows the two joints that bracket t, weighted linearly
between them, so the rest pose is exactly the rendered one.

Spring parameters come from the animation's spring-mass model (:class:`diffhair.physics.HairSimulation`)
and are documented in docs/export.md:

- stiffness: the animation's shape spring, which pulls a particle back to the styled pose and
  weakens towards the tip as (1 - t)^2 + 0.02, scaled to VRM's default stiffness 1 at the root;
- drag: the animation's velocity damping over one frame at 60 frames a second;
- gravity: none. The styled pose already hangs under gravity, and the animation applies only
  the change of gravity when the head tilts, which VRM's springs cannot express; a constant
  gravity on top of the pose would make the styled hair droop;
- hit radius: half the lock's width at the joint;
- the head collider: the head sphere, shrunk where a joint (with its hit radius) would be inside
  it at rest, so that the styled pose collides with nothing (a collider that pushed the rest pose
  out would puff the hair up; the animation keeps the rest pose collision-free the same way).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import DiffhairError
from ..model import HairLayout, HairParams, width_profile
from .common import point_fractions

#: HairSimulation's velocity damping per second (diffhair/physics.py).
DAMPING = 4.0
#: Joints of a chain when strands are gathered into clumps under a budget.
CLUMP_JOINTS = 5
#: gravityPower of every joint: the styled pose already hangs under gravity (see above).
GRAVITY_POWER = 0.0


@dataclass
class Rig:
    positions: np.ndarray  # (j, 3) rest positions of the hair's joints (diffhair units)
    chains: list[np.ndarray]  # each chain's joints, root first, end joint last
    fractions: list[np.ndarray]  # each chain's joints' arc-length fractions (0 .. 1)
    chain_of_strand: np.ndarray  # (s,) the chain each strand follows
    stiffness: np.ndarray  # (j,) spring stiffness per joint
    hit_radius: np.ndarray  # (j,) diffhair units
    head_radius: float  # the head collider's radius, diffhair units
    drag: float
    gravity_power: float
    skin_joints: np.ndarray  # (n, 2) the two joints each particle follows
    skin_weights: np.ndarray  # (n, 2) their weights (sum 1)

    @property
    def parent(self) -> np.ndarray:
        """(j,) each joint's parent joint, -1 for a chain's first (its parent is the head bone)."""
        parent = np.full(len(self.positions), -1)
        for chain in self.chains:
            parent[chain[1:]] = chain[:-1]
        return parent


def _clumps(roots: np.ndarray, k: int) -> np.ndarray:
    """k groups of neighbouring roots (k-means from farthest-point seeds: deterministic)."""
    seeds = [int(np.argmax(np.linalg.norm(roots - roots.mean(0), axis=1)))]
    for _ in range(1, k):
        d = np.min(np.linalg.norm(roots[:, None] - roots[seeds][None], axis=-1), axis=1)
        seeds.append(int(np.argmax(d)))
    centres = roots[seeds]
    for _ in range(20):
        label = np.argmin(np.linalg.norm(roots[:, None] - centres[None], axis=-1), axis=1)
        centres = np.array([roots[label == c].mean(0) if np.any(label == c) else centres[c] for c in range(k)])
    return np.argmin(np.linalg.norm(roots[:, None] - centres[None], axis=-1), axis=1)


def _at_fractions(curve: np.ndarray, cum: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Points of one strand's dense curve at arc-length fractions ``f``."""
    target = f * cum[-1]
    return np.stack([np.interp(target, cum, curve[:, d]) for d in range(3)], axis=1)


def hair_rig(layout: HairLayout, hair: HairParams, max_bones: int | None = None) -> Rig:
    """Chains of joints for the hair: one per strand with a joint at each control point, or
    under ``max_bones`` (the hair's joints in all) fewer chains, of clumps of strands."""
    points = np.asarray(hair.points, np.float64)
    counts = np.asarray(layout.counts)
    real = np.flatnonzero(np.asarray(layout.size) > 0)
    fractions, curve, cum = point_fractions(points, counts)
    if max_bones is not None and max_bones < 2:
        raise DiffhairError(f"--max-bones {max_bones}: a chain needs at least 2 joints")
    chain_of_strand = np.full(len(counts), -1)
    chain_points, chain_fractions = [], []
    if max_bones is None or counts[real].sum() <= max_bones:
        for c, s in enumerate(real):
            chain_of_strand[s] = c
            chain_points.append(points[s, :counts[s]])
            chain_fractions.append(fractions[s, :counts[s]])
    else:
        joints = min(CLUMP_JOINTS, max_bones)
        k = max(1, min(len(real), max_bones // joints))
        label = _clumps(points[real, 0], k)
        f = np.linspace(0.0, 1.0, joints)
        for c in range(k):
            members = real[label == c]
            if not len(members):
                continue
            chain_of_strand[members] = len(chain_points)
            chain_points.append(np.mean([_at_fractions(curve[s], cum[s], f) for s in members], axis=0))
            chain_fractions.append(f)

    chains, start = [], 0
    for p in chain_points:
        chains.append(np.arange(start, start + len(p)))
        start += len(p)
    positions = np.concatenate(chain_points)
    f_all = np.concatenate(chain_fractions)
    widths = np.asarray(hair.widths, np.float64)
    chain_width = np.zeros(len(chains))
    for s in real:
        chain_width[chain_of_strand[s]] = max(chain_width[chain_of_strand[s]], widths[s])
    joint_width = np.concatenate([np.full(len(c), w) for c, w in zip(chains, chain_width)])
    hit_radius = np.maximum(0.5 * joint_width * np.asarray(width_profile(f_all, float(layout.shift_x))), 0.0)
    stiffness = (1.0 - f_all) ** 2 + 0.02  # HairSimulation's shape spring over its value at the root

    # Skin: each particle between the two joints of its chain that bracket its fraction.
    strand, t = np.asarray(layout.strand), np.asarray(layout.t, np.float64)
    skin_joints = np.zeros((len(t), 2), int)
    skin_weights = np.zeros((len(t), 2))
    for s in real:
        c = chain_of_strand[s]
        mine = slice(layout.first[s], layout.first[s] + layout.size[s])
        f = chain_fractions[c]
        i = np.clip(np.searchsorted(f, t[mine], side="right") - 1, 0, len(f) - 2)
        w = np.clip((t[mine] - f[i]) / np.maximum(f[i + 1] - f[i], 1e-12), 0.0, 1.0)
        skin_joints[mine] = np.stack([chains[c][i], chains[c][i + 1]], axis=1)
        skin_weights[mine] = np.stack([1.0 - w, w], axis=1)
    assert np.all(chain_of_strand[strand] >= 0)
    clearance = np.linalg.norm(positions - np.asarray(layout.head_center), axis=1) - hit_radius
    head_radius = float(min(float(layout.head_radius), clearance.min()))
    return Rig(positions, chains, chain_fractions, chain_of_strand, stiffness, hit_radius, head_radius,
               drag=float(1.0 - np.exp(-DAMPING / 60.0)), gravity_power=GRAVITY_POWER,
               skin_joints=skin_joints, skin_weights=skin_weights)
