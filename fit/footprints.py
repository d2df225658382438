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


#: At most this many (splat, pixel) pairs are tested at once: bounded memory on wide strands, and
#: chunks that stay in the processor's cache (1 << 21 took three times as long as this).
PAIRS_PER_CHUNK = 1 << 15


def covered_pixels(uv: np.ndarray, r: np.ndarray, nxt: np.ndarray, splats: np.ndarray,
                   box: tuple[int, int, int, int]):
    """The pixels each segment splat covers (hard, as :func:`segment_mask`), for the splats
    ``splats`` in that order, within ``box`` = (x0, y0, x1, y1): chunks of (splat, y, x), each
    splat tested only over its own bounding box (a tapered capsule lies inside the box of its two
    end discs). One vectorised test per chunk, where a loop over the splats spent most of a small
    fit's host time in the interpreter."""
    x0, y0, x1, y1 = box
    d, dr = uv[nxt] - uv, r[nxt] - r
    # The box of the two end discs: each disc between them (centre and radius both linear in u)
    # lies inside it.
    lo = np.minimum(uv - r[:, None], uv[nxt] - r[nxt, None])
    hi = np.maximum(uv + r[:, None], uv[nxt] + r[nxt, None])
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
    front of the head (:func:`covered_pixels`). ``paint_strands`` paints many at once."""

    def __init__(self, uv, r, z, head_z: np.ndarray):
        (painted,) = paint_strands(uv, r, z, np.array([0, len(r)]), head_z)
        self.y0, self.x0, self.mask, self.box = painted.y0, painted.x0, painted.mask, painted.box

    @classmethod
    def _of(cls, y0: int, x0: int, mask: np.ndarray) -> "StrandPaint":
        paint = cls.__new__(cls)
        paint.y0, paint.x0, paint.mask = y0, x0, mask
        paint.box = (slice(y0, y0 + mask.shape[0]), slice(x0, x0 + mask.shape[1]))
        return paint

    def add_to(self, count: np.ndarray, sign: int) -> None:
        count[self.box] += sign * self.mask


def paint_strands(uv: np.ndarray, r: np.ndarray, z: np.ndarray, ends: np.ndarray, head_z: np.ndarray
                  ) -> list[StrandPaint]:
    """Strands of particles ``ends[k]:ends[k + 1]`` (root first), each painted on its own as
    :class:`StrandPaint` paints one, all in one vectorised pass (the trim paints some thousand
    trial strands a pass), in chunks of :data:`PAIRS_PER_CHUNK` pairs. Each strand's box
    holds its discs, so its capsules (their hull) too: testing them against the whole image
    gives the pixels that testing them against their strand's box does."""
    h, w = head_z.shape
    ends = np.asarray(ends)
    starts, stops = ends[:-1], ends[1:]

    def whole(v, most):  # clipped before the cast, which rounds toward zero as int() does
        return np.clip(v, -1, most).astype(np.int64)

    y0 = np.maximum(whole(np.minimum.reduceat(uv[:, 1] - r, starts), h), 0)
    x0 = np.maximum(whole(np.minimum.reduceat(uv[:, 0] - r, starts), w), 0)
    y1 = np.minimum(whole(np.maximum.reduceat(uv[:, 1] + r, starts), h) + 1, h)
    x1 = np.minimum(whole(np.maximum.reduceat(uv[:, 0] + r, starts), w) + 1, w)
    empty = (y0 >= y1) | (x0 >= x1)
    y0[empty], x0[empty], y1[empty], x1[empty] = 0, 0, 0, 0
    bh, bw = y1 - y0, x1 - x0
    base = np.concatenate([[0], np.cumsum(bh * bw)])
    flat = np.zeros(base[-1], bool)
    nxt = np.arange(len(r)) + 1
    nxt[stops - 1] = stops - 1  # a strand's last particle is a disc
    strand = np.repeat(np.arange(len(starts)), stops - starts)
    for i, ys, xs in covered_pixels(uv, r, nxt, np.nonzero(z > 0)[0], (0, 0, w, h)):
        front = z[i] < head_z[ys, xs]
        k, ys, xs = strand[i[front]], ys[front], xs[front]
        flat[base[k] + (ys - y0[k]) * bw[k] + xs - x0[k]] = True
    return [StrandPaint._of(int(y0[k]), int(x0[k]), flat[base[k]:base[k + 1]].reshape(bh[k], bw[k]))
            for k in range(len(starts))]


def strand_paintings(layout: HairLayout, hair: HairParams, camera: Camera, head_z: np.ndarray | None = None
                     ) -> dict[int, StrandPaint]:
    """Each real strand's segment splats painted on their own (in front of the head, whose depth
    :func:`head_hits` gives where ``head_z`` is not given), by strand."""
    if head_z is None:
        head_z, _ = head_hits(layout, camera)
    parts = particles_jit(layout, hair)
    uv, r, z = discs(camera, parts.position, parts.width)
    strands = np.nonzero(layout.real_strands)[0]
    first, size = np.asarray(layout.first)[strands], np.asarray(layout.size)[strands]
    index = np.concatenate([np.arange(a, a + n) for a, n in zip(first, size)])
    ends = np.concatenate([[0], np.cumsum(size)])
    return dict(zip(map(int, strands), paint_strands(uv[index], r[index], z[index], ends, head_z)))


def exclusive_pixels(paint: dict[int, StrandPaint], shape: tuple[int, int]) -> dict[int, int]:
    """For each strand, the pixels that it alone covers: what the silhouette loses without it."""
    count = np.zeros(shape, np.int32)
    for p in paint.values():
        p.add_to(count, 1)
    return {s: int(np.sum(p.mask & (count[p.box] == 1))) for s, p in paint.items()}
