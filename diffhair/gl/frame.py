"""What the host computes for a GL frame: the highlight strips (the JAX renderer's code, jitted),
the content rectangle and the head's footprint the passes are bounded by, and the reference
pass's runs of segment splats.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from ..camera import Camera
from ..body import as_capsules
from ..constants import FAR, MAX_CAPSULES, NEAR
from ..model import HairLayout, Particles, ShadingParams
from ..render.highlight import link_groups, specular_groups, strip_segments
from ..render.pipeline import Sharpness

#: The JAX renderer's hard settings, which the GL pipeline reproduces (and two of them as host
#: floats: a JAX scalar in numpy arithmetic would turn it into JAX calls).
HARD = Sharpness.hard()
AA_PX, OUTLINE_SOFTNESS = float(HARD.aa_px), float(HARD.outline)
_STRIP_KEYS = ("ax", "ay", "bx", "by", "nx", "ny", "hw", "zig", "j", "links", "o", "z")
#: Segment splats one reference-pass instance draws at most (reference.vert lists RUN + 1 points).
RUN = 4
#: Per run: its RUN + 1 particles (position, width) and their N.L, each splat's root fade, and the
#: strand, the run's length and its direction.
_RUN_FLOATS = 4 * (RUN + 1) + (RUN + 1) + RUN + 3


@partial(jax.jit, static_argnums=3)
def _frame_inputs(layout: HairLayout, parts: Particles, shading: ShadingParams, max_groups: int,
                  camera: Camera):
    """The highlight strips' segments (pixels) for one view and light, and the groups dropped."""
    groups = specular_groups(layout, parts, shading, HARD.specular, max_groups)
    links = link_groups(layout, groups, shading.link_distance)
    items, _, _ = strip_segments(groups, links, camera, shading, HARD.aa_px)
    segments = jnp.stack([items[k] for k in _STRIP_KEYS], axis=1)
    return segments, groups.dropped


def content_rect(camera: Camera, positions: np.ndarray, widths: np.ndarray, head_center, head_radius: float,
                 margin: float = 2.0, body=()) -> tuple[int, int, int, int]:
    """The pixel box (x0, y0, x1, y1; image rows down) that holds every billboard and the body's
    outline (the head, and the capsules of ``body``), grown by the Sobel kernel's reach; the whole
    image when something is behind the eye. A sphere is bounded by its bounding cube's corners:
    all in front of the eye, the convex hull of their projections holds the sphere's (a capsule:
    the cubes of its end spheres)."""
    rot, eye = np.asarray(camera.rotation, np.float64), np.asarray(camera.eye, np.float64)
    focal, principal = np.asarray(camera.focal, np.float64), np.asarray(camera.principal, np.float64)
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], np.float64)
    spheres = [(np.asarray(head_center, np.float64), head_radius)]
    spheres += [(c[k:k + 3], c[6]) for c in as_capsules(body) for k in (0, 3)]
    cube = np.concatenate([c + r * corners for c, r in spheres])
    points = np.concatenate([np.asarray(positions, np.float64), cube]) - eye
    pc = points @ rot.T
    z = pc[:, 2]
    if np.any(z <= NEAR):
        return 0, 0, camera.width, camera.height
    uv = pc[:, :2] / z[:, None] * focal + principal
    n = len(positions)
    reach = np.concatenate([0.5 * np.asarray(widths, np.float64) * np.sqrt(focal[0] * focal[1]) / z[:n] + 0.5,
                            np.zeros(len(cube))]) + AA_PX + margin
    lo = np.floor((uv - reach[:, None]).min(axis=0))
    hi = np.ceil((uv + reach[:, None]).max(axis=0))
    x0, y0 = np.clip(lo, 0, [camera.width, camera.height]).astype(int)
    x1, y1 = np.clip(hi, 0, [camera.width, camera.height]).astype(int)
    return int(x0), int(y0), int(max(x1, x0)), int(max(y1, y0))


def head_footprint(camera: Camera, head_center, head_radius: float) -> tuple[float, float, float]:
    """Where the head sphere can be in the image: its centre's projection (pixels) and a reach
    beyond which no pixel sees it. A point c + e of the sphere (|e| <= r, depth >= c.z - r)
    projects within f r / (c.z - r) (1 + |c.xy| / c.z) of c's projection; the silhouette's
    anti-aliasing and a pixel more are added. Unbounded when the eye is at or in the head."""
    rot, eye = np.asarray(camera.rotation, np.float64), np.asarray(camera.eye, np.float64)
    focal, principal = np.asarray(camera.focal, np.float64), np.asarray(camera.principal, np.float64)
    hc = rot @ (np.asarray(head_center, np.float64) - eye)
    near = hc[2] - head_radius
    if near <= NEAR:
        return 0.0, 0.0, 1e30
    uv = hc[:2] / hc[2] * focal + principal
    reach = focal.max() * head_radius / near * (1.0 + np.hypot(*hc[:2]) / hc[2]) + AA_PX + 1.0
    return float(uv[0]), float(uv[1]), float(reach)


def body_uniforms(camera: Camera, body) -> dict:
    """head.glsl's capsules (padded to MAX_CAPSULES; ``body_count`` is compiled in as
    BODY_CAPSULES) and the camera depth nearer than which nothing of them is (``FAR`` without
    any): a splat nearer than the body's nearest point is never behind it."""
    caps = as_capsules(body)
    padded = np.zeros((MAX_CAPSULES, 7))
    padded[:len(caps)] = caps
    rot, eye = np.asarray(camera.rotation, np.float64), np.asarray(camera.eye, np.float64)
    ends = (np.concatenate([caps[:, 0:3], caps[:, 3:6]]) - eye) @ rot[2]
    near = float((ends - np.tile(caps[:, 6], 2)).min()) if len(caps) else FAR
    return {"body_count": len(caps), "capsule_a": [tuple(c[[0, 1, 2, 6]]) for c in padded],
            "capsule_b": [tuple(c[3:6]) for c in padded], "body_near": near}


def splat_runs(starts: np.ndarray, ends: np.ndarray, longest: int):
    """Cut the segment splats, in drawing order (splat k runs from particle ``starts[k]`` to
    ``ends[k]``), into runs of at most ``longest`` that follow one another along a strand: each
    splat ends where the next one starts (a run drawn root to tip), or starts where the next one
    ends (drawn tip to root: reversed). Returns each run's splats (m, RUN; the last repeated past
    its length), its RUN + 1 particles from one end to the other (splat j of a run joins
    particles j and j + 1, the last repeated past its end), its length and whether it is
    reversed."""
    n = len(starts)
    link = np.where(ends[:-1] == starts[1:], 1, np.where(ends[1:] == starts[:-1], 2, 0))  # k -> k + 1
    cut = np.ones(n, bool)  # a new chain starts here: no link to the splat before, or another kind
    cut[1:] = link == 0
    cut[2:] |= (link[:-1] != 0) & (link[:-1] != link[1:])
    chain_start = np.nonzero(cut)[0]
    place = np.arange(n) - chain_start[np.cumsum(cut) - 1]
    first = np.nonzero(place % longest == 0)[0]
    count = np.diff(np.append(first, n))
    reverse = np.zeros(len(first), bool)
    multi = count > 1
    reverse[multi] = link[first[multi]] == 2
    last = first + count - 1
    k = np.minimum(first[:, None] + np.arange(RUN + 1), last[:, None])
    along = np.where(reverse[:, None], ends[k], starts[k])
    end = np.where(reverse, starts[last], ends[last])
    points = np.where(np.arange(RUN + 1) < count[:, None], along, end[:, None])
    return starts[k[:, :RUN]], points, count, reverse
