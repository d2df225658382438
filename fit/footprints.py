"""Which particle each pixel shows: the segment splats painted hard in the renderer's drawing
order, on the host. The discrete steps of a fit (the shading search, the tip trim) ask what the
drawing says about each particle, and a particle's footprint is the answer, which its centre
pixel alone is not: splats overlap many deep, and the one on top at a pixel often has its centre
several pixels away."""

from __future__ import annotations

import jax
import numpy as np

from diffhair.camera import Camera
from diffhair.model import HairLayout, HairParams, particles_jit, segment_ends
from diffhair.order import draw_order
from diffhair.render.splat import Body

#: :func:`particle_footprints` marks pixels where the head is in front with this.
HEAD = -2


# Compiled, not run op by op: each operation run alone is a program of its own, compiled for
# every image size and particle count (some forty of them a fit, about 5 s of a cold start).
#: The renderer's body maps, compiled once for the host-side passes.
body_maps = jax.jit(Body.maps)


@jax.jit
def _project_discs(camera: Camera, position, width):
    uv, z = camera.project(position)
    return uv, 0.5 * width * camera.pixel_scale(z), z


def head_hits(layout: HairLayout, camera: Camera) -> tuple[np.ndarray, np.ndarray]:
    """Camera depth of the body (the head sphere, and the neck and shoulders where the model has
    them) at every pixel (inf off it) and its unit normal: the renderer's body maps, hard-edged."""
    cov, depth, normal = (np.asarray(a, np.float64)
                          for a in body_maps(camera, layout.head_center, layout.head_radius, 1e-3, layout.body))
    return np.where(cov > 0.5, depth, np.inf), normal


def discs(camera: Camera, position, width) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pixel centre, pixel radius (at least half a pixel) and camera depth of particles at
    ``position`` (n, 3) of billboard ``width`` (n,) world units."""
    n = len(position)
    size = 1 << max(n - 1, 1).bit_length()  # padded to a power of two: the trim's counts vary
    dtype = camera.focal.dtype
    pos = np.zeros((size, 3), dtype)
    pos[:n] = np.asarray(position)
    pos[n:] = np.asarray(camera.eye) + np.asarray(camera.rotation)[2]  # in front of the camera
    wid = np.zeros(size, dtype)
    wid[:n] = np.asarray(width)
    uv, r, z = (np.asarray(a, np.float64)[:n] for a in _project_discs(camera, pos, wid))
    return uv, np.maximum(r, 0.5), z


def segment_mask(xs: np.ndarray, ys: np.ndarray, a: np.ndarray, d: np.ndarray, r: np.ndarray,
                 dr: np.ndarray) -> np.ndarray:
    """(n, len(ys), len(xs)): which pixel centres each segment splat covers, hard (as the
    renderer's :func:`~diffhair.render.splat.capsule_alpha` at its hard settings): within
    r + u dr of the point a + u d nearest them, u in [0, 1]."""
    return _within(xs[None, None, :] - a[:, 0, None, None], ys[None, :, None] - a[:, 1, None, None],
                   d[:, 0, None, None], d[:, 1, None, None], r[:, None, None], dr[:, None, None])


def _within(ox, oy, dx, dy, r, dr) -> np.ndarray:
    """Whether points at offset (ox, oy) from a segment's start lie within r + u dr of the point
    u of the segment (dx, dy) nearest them, u in [0, 1] (arrays broadcast)."""
    len2 = dx * dx + dy * dy
    u = np.clip(np.where(len2 > 1e-4, (ox * dx + oy * dy) / np.maximum(len2, 1e-4), 0.0), 0.0, 1.0)
    rr = r + u * dr
    return (ox - u * dx) ** 2 + (oy - u * dy) ** 2 <= rr * rr


#: At most this many (splat, pixel) pairs are tested at once: bounded memory on wide strands.
PAIRS_PER_CHUNK = 1 << 21


def covered_pixels(uv: np.ndarray, r: np.ndarray, nxt: np.ndarray, splats: np.ndarray,
                   box: tuple[int, int, int, int]):
    """The pixels each segment splat covers (hard, as :func:`segment_mask`), for the splats
    ``splats`` in that order, within ``box`` = (x0, y0, x1, y1): chunks of (splat, y, x), each
    splat tested only over its own bounding box (a tapered capsule lies inside the box of its two
    end discs). One vectorised test per chunk, where a loop over the splats spent most of a small
    fit's host time in the interpreter."""
    x0, y0, x1, y1 = box
    d, dr = uv[nxt] - uv, r[nxt] - r
    reach = np.maximum(r, r[nxt])[:, None]
    lo, hi = np.minimum(uv, uv[nxt]) - reach, np.maximum(uv, uv[nxt]) + reach
    # Clipped before the cast, so splats far off the image give no huge integers; int() rounds
    # toward zero as the cast does.
    bx0 = np.maximum(np.clip(lo[splats, 0], -1, x1).astype(np.int64), x0)
    by0 = np.maximum(np.clip(lo[splats, 1], -1, y1).astype(np.int64), y0)
    bx1 = np.minimum(np.clip(hi[splats, 0], -1, x1).astype(np.int64) + 1, x1)
    by1 = np.minimum(np.clip(hi[splats, 1], -1, y1).astype(np.int64) + 1, y1)
    bw, bh = np.maximum(bx1 - bx0, 0), np.maximum(by1 - by0, 0)
    area = bw * bh
    ends = np.cumsum(area)
    first = 0
    while first < len(splats):
        last = max(int(np.searchsorted(ends, ends[first] - area[first] + PAIRS_PER_CHUNK, "right")), first + 1)
        k = np.arange(first, last)
        j = np.repeat(k, area[k])  # index into splats, one per pair
        offset = np.arange(len(j)) - np.repeat(ends[k] - area[k] - (ends[first] - area[first]), area[k])
        xs = bx0[j] + offset % np.maximum(bw[j], 1)
        ys = by0[j] + offset // np.maximum(bw[j], 1)
        i = splats[j]
        inside = _within(xs + 0.5 - uv[i, 0], ys + 0.5 - uv[i, 1], d[i, 0], d[i, 1], r[i], dr[i])
        yield i[inside], ys[inside], xs[inside]
        first = last


def particle_footprints(layout: HairLayout, hair: HairParams, camera: Camera) -> tuple[np.ndarray, np.ndarray]:
    """Which particle each pixel shows (-1 for nothing, :data:`HEAD` for the head) and its
    camera depth (inf for nothing): the segment splats painted hard back to front, the head
    sphere hiding what lies behind it."""
    parts = particles_jit(layout, hair)
    pos = np.asarray(parts.position, np.float64)
    uv, r, z = discs(camera, parts.position, parts.width)
    nxt = np.asarray(segment_ends(layout))
    w, h = camera.width, camera.height
    order = draw_order(layout, pos, np.asarray(camera.eye, np.float64))
    real = np.asarray(layout.size)[np.asarray(layout.strand)] > 0
    drawn = order[(z[order] > 0) & (z[nxt[order]] > 0) & real[order]]
    rank = np.empty(len(uv), np.int64)
    rank[drawn] = np.arange(len(drawn))
    top = np.full(h * w, -1, np.int64)  # the latest-drawn splat's rank at each pixel: the one on top
    for i, ys, xs in covered_pixels(uv, r, nxt, drawn, (0, 0, w, h)):
        np.maximum.at(top, ys * w + xs, rank[i])
    owner = np.where(top >= 0, drawn[np.maximum(top, 0)], -1).reshape(h, w)
    owner_z = np.where(owner >= 0, z[np.maximum(owner, 0)], np.inf)
    head_z, _ = head_hits(layout, camera)
    front = head_z < owner_z
    owner[front] = HEAD
    return owner, np.where(front, head_z, owner_z)


class StrandPaint:
    """A strand's segment splats painted into a box of the image: which pixels of it they show in
    front of the head (:func:`covered_pixels`)."""

    def __init__(self, uv, r, z, head_z: np.ndarray):
        h, w = head_z.shape
        self.y0, self.x0 = max(int(np.min(uv[:, 1] - r)), 0), max(int(np.min(uv[:, 0] - r)), 0)
        y1, x1 = min(int(np.max(uv[:, 1] + r)) + 1, h), min(int(np.max(uv[:, 0] + r)) + 1, w)
        if self.y0 >= y1 or self.x0 >= x1:
            self.y0, self.x0, y1, x1 = 0, 0, 0, 0
        self.mask = np.zeros((y1 - self.y0, x1 - self.x0), bool)
        self.box = (slice(self.y0, y1), slice(self.x0, x1))
        nxt = np.minimum(np.arange(len(r)) + 1, len(r) - 1)  # a strand's particles, root first
        for i, ys, xs in covered_pixels(uv, r, nxt, np.nonzero(z > 0)[0], (self.x0, self.y0, x1, y1)):
            front = z[i] < head_z[ys, xs]
            self.mask[ys[front] - self.y0, xs[front] - self.x0] = True

    def add_to(self, count: np.ndarray, sign: int) -> None:
        count[self.box] += sign * self.mask


def strand_paintings(layout: HairLayout, hair: HairParams, camera: Camera) -> dict[int, StrandPaint]:
    """Each real strand's segment splats painted on their own (in front of the head), by strand."""
    head_z, _ = head_hits(layout, camera)
    parts = particles_jit(layout, hair)
    uv, r, z = discs(camera, parts.position, parts.width)
    return {int(s): StrandPaint(uv[sl], r[sl], z[sl], head_z)
            for s in np.nonzero(layout.real_strands)[0]
            for sl in [slice(layout.first[s], layout.first[s] + layout.size[s])]}


def exclusive_pixels(paint: dict[int, StrandPaint], shape: tuple[int, int]) -> dict[int, int]:
    """For each strand, the pixels that it alone covers: what the silhouette loses without it."""
    count = np.zeros(shape, np.int32)
    for p in paint.values():
        p.add_to(count, 1)
    return {s: int(np.sum(p.mask & (count[p.box] == 1))) for s, p in paint.items()}
