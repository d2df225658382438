"""Strands grown into drawn hair that nothing covers, from strands the silhouette does not need.

A template's strands can only bend so far from where they start: a twin tail, a spike, a lock
over the shoulder that no template has stays uncovered however long Adam runs, while the
strands at the back of the head, hidden behind it and the front hair, take no part in the
picture. Between Adam steps, as 3D Gaussian splatting moves its Gaussians, :func:`regrow` lays
such strands (:func:`free_strands`: hidden ones, and those that show only over other hair)
along the uncovered regions (and the thin tufts, an ahoge, that reach far out) instead: each
region's middle line is traced from where it meets the fitted hair (or comes nearest the head)
to its far end, and one more to each branch that reaches far out (a crown's spikes that one
region joins), lifted to the depth of the head's centre (in front of the head where it crosses
the head's image), rooted on the scalp next to it, and given the thickness along it. The model
keeps its sizes (strands, control points, particles), so nothing compiles again.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import jax.numpy as jnp
import numpy as np
from scipy import ndimage
from skimage.graph import MCP_Geometric
from skimage.measure import label

from diffhair.camera import Camera
from diffhair.model import HairLayout, HairParams, width_profile
from diffhair.physics import settle

from .footprints import exclusive_pixels, head_hits, particle_footprints, strand_paintings

#: An uncovered region must hold at least this share of the drawn hair, and this many pixels.
MIN_SHARE = 0.01
MIN_PIXELS = 24
#: A tuft (an ahoge, a spike's point): an uncovered region too thin for the opening that takes
#: slivers away, or too small for MIN_SHARE, counts where it reaches this many head radii out
#: from the covered hair.
#: The slivers along the covered hair's edge reach a pixel or two; the generator's ahoges reach
#: 0.45 to 0.5 radii past a fitted crown (tuning seeds 20 to 31).
TUFT_REACH = 0.35
#: A strand counts as hidden when it shows on at most this many pixels; any strand is free to
#: move when it alone covers at most ALONE_PIXELS (the rest of what it covers, others cover too).
HIDDEN_PIXELS = 4
ALONE_PIXELS = 4
#: At most this many strands side by side in one region, and no more strands than this in all
#: one event.
MAX_ACROSS = 4
MAX_GROWN = 12
#: This share of the real strands, the hidden ones farthest back, always stays where it is: the
#: back of the head must stay covered from other views.
KEEP_HIDDEN = 0.15
#: A strand laid across the head's image runs this many radii in front of the head's surface.
FRONT_GAP = 0.1


@dataclass(frozen=True)
class Grown:
    """What one event found and did: the uncovered regions (and their pixels), the strands free
    to move, and the strands it laid anew, the regions they went to and the lines along them."""

    gaps: int
    uncovered_px: int
    free: int
    strands: tuple[int, ...] = ()
    regions: int = 0
    lines: int = 0  # the middle lines laid along them: a region's branches are one each

    def line(self) -> str:
        if not self.gaps:
            return "no uncovered hair to grow into"
        found = f"{self.gaps} uncovered regions ({self.uncovered_px} px)"
        if not self.strands:
            return f"{found}, no strand free to grow into them"
        return f"grew {len(self.strands)} strands into {self.regions} of {found}; {self.free} were free"


def uncovered_regions(owner: np.ndarray, hair: np.ndarray) -> list[np.ndarray]:
    """Drawn hair no strand covers, opened so slivers along covered edges do not count, as one
    mask per region large enough to grow into, largest first."""
    gap = hair & (owner < 0)
    gap = ndimage.binary_opening(gap, structure=np.ones((3, 3), bool), iterations=2)
    lab = label(gap, connectivity=2)
    least = max(MIN_PIXELS, MIN_SHARE * int(hair.sum()))
    sizes = np.bincount(lab.ravel())
    keep = [i for i in np.argsort(-sizes) if i > 0 and sizes[i] >= least]
    return [lab == i for i in keep]


def uncovered_tufts(owner: np.ndarray, hair: np.ndarray, reach_px: float,
                    regions: list[np.ndarray] = ()) -> list[np.ndarray]:
    """The drawn tufts no strand covers (an ahoge, a spike's point): uncovered regions, apart
    from ``regions``, too thin or too small for them (at least MIN_PIXELS), that reach
    ``reach_px`` or farther from the covered hair, farthest first. A tuft is the gap's pixels
    more than a sliver's width from the covered hair, so it is not joined to the slivers along
    the edge it leaves. With nothing covered there is nothing for a tuft to leave."""
    if not (owner >= 0).any():
        return []
    gap = hair & (owner < 0)
    reach = ndimage.distance_transform_edt(owner < 0)
    lab = label(gap & (reach > 1.5), connectivity=2)
    if not lab.max():
        return []
    taken = set(np.unique(lab[np.any(regions, axis=0)]).tolist()) if len(regions) else set()
    far = ndimage.maximum(reach, lab, index=np.arange(lab.max() + 1))
    sizes = np.bincount(lab.ravel())
    return [lab == i for i in np.argsort(-far)
            if i > 0 and i not in taken and far[i] >= reach_px and sizes[i] >= MIN_PIXELS]


def runs_under(points_uv: np.ndarray, mask: np.ndarray, share: float = 0.9) -> bool:
    """Whether the polyline ``points_uv`` (n, 2 pixel coordinates) lies on ``mask`` along at
    least ``share`` of its length (sampled every half pixel)."""
    if len(points_uv) < 2:
        return True
    at = _lay(points_uv, max(2, int(2 * np.sum(np.linalg.norm(np.diff(points_uv, axis=0), axis=1)))))
    h, w = mask.shape
    px = np.clip(at.astype(int), 0, (w - 1, h - 1))
    return float(np.mean(mask[px[:, 1], px[:, 0]])) >= share


def _traced(cost: np.ndarray, sources: np.ndarray, end) -> np.ndarray:
    """The cheapest path over ``cost`` from the nearest of ``sources`` ((n, 2) rows and columns) to
    ``end``, as (row, column) pixels from the source."""
    mcp = MCP_Geometric(cost)
    mcp.find_costs(sources, [end])
    return np.array(mcp.traceback(end), int)


def _thickness(edge: np.ndarray, path_rc: np.ndarray) -> float:
    """How thick a region is along a path through it (``edge``: its distance transform), from its
    middle half, where the path's ends do not thin it."""
    middle = path_rc[len(path_rc) // 4: max(len(path_rc) * 3 // 4, len(path_rc) // 4 + 1)]
    return 2.0 * float(np.median(edge[middle[:, 0], middle[:, 1]]))


def middle_line(region: np.ndarray, covered: np.ndarray, head_uv: np.ndarray) -> tuple[np.ndarray, float]:
    """The region's middle line as pixel centres (n, 2) in (u, v), from the middle of where it
    meets the covered hair (or, apart from it, its pixel nearest the head) to the pixel farthest
    along the region from there, and the region's thickness in pixels along it."""
    touching = region & ndimage.binary_dilation(covered, iterations=2)
    return _middle_line(region, touching, ndimage.distance_transform_edt(region), head_uv)


def _middle_line(region, touching, edge, head_uv) -> tuple[np.ndarray, float]:
    """:func:`middle_line`, given where the region meets the covered hair and its distance
    transform ``edge``."""
    if touching.any():  # the middle of where it meets the covered hair
        ty, tx = np.nonzero(touching)
        i = np.argmin((tx - tx.mean()) ** 2 + (ty - ty.mean()) ** 2)
        start = (ty[i], tx[i])
    else:
        ys, xs = np.nonzero(region)
        i = np.argmin((xs - head_uv[0]) ** 2 + (ys - head_uv[1]) ** 2)
        start = (ys[i], xs[i])
    inside = np.where(region, 1.0, np.inf)
    dist, _ = MCP_Geometric(inside).find_costs([start])
    far = np.unravel_index(np.argmax(np.where(np.isfinite(dist), dist, -1.0)), dist.shape)
    # The path keeps to the middle: a step costs less the farther it is from the region's edge.
    path = _traced(np.where(region, 1.0 / (1.0 + edge), np.inf), [start], far)
    return path[:, ::-1] + 0.5, _thickness(edge, path)


def branch_lines(region: np.ndarray, covered: np.ndarray, head_uv: np.ndarray, reach_px: float,
                 most: int) -> list[tuple[np.ndarray, float]]:
    """The region's middle line (:func:`middle_line`) and then, up to ``most`` lines in all, one
    for each branch whose tip lies ``reach_px`` or farther along the region from the lines so far
    and the covered hair, farther than the region is thick along the first line and than twice
    the deepest place on the way to it (across a wide ring round the cap is no branch), farthest
    first: the spikes of a crown that one gap joins into a ring round the fitted cap, a side lock
    beside a twin tail. A branch's line runs from where the hair leading to its tip leaves the
    covered hair (a spike from its own base), with the thickness of its own part, the part
    past the lines laid before it."""
    touching = region & ndimage.binary_dilation(covered, iterations=2)
    edge = ndimage.distance_transform_edt(region)
    first, thick = _middle_line(region, touching, edge, head_uv)
    lines = [(first, thick)]
    if not touching.any():
        return lines
    inside = np.where(region, 1.0, np.inf)
    middle = np.where(region, 1.0 / (1.0 + edge), np.inf)
    roots = np.argwhere(touching)
    laid = np.zeros(region.shape, bool)
    h, w = region.shape

    def lay(path):
        px = np.clip((path - 0.5).astype(int), 0, (w - 1, h - 1))
        laid[px[:, 1], px[:, 0]] = True

    lay(first)
    while len(lines) < most:
        sources = np.argwhere(touching | laid)
        dist, _ = MCP_Geometric(inside).find_costs(sources)
        dist = np.where(np.isfinite(dist) & region, dist, -1.0)
        far = np.unravel_index(np.argmax(dist), dist.shape)
        if dist[far] < max(reach_px, thick):
            break
        own = _traced(middle, sources, far)  # from the lines so far or the covered hair
        if dist[far] < 2.0 * edge[own[:, 0], own[:, 1]].max():
            break
        path = _traced(middle, roots, far)[:, ::-1] + 0.5
        lay(path)
        lines.append((path, _thickness(edge, own)))
    return lines


def _smooth(path: np.ndarray, sigma: float) -> np.ndarray:
    if len(path) < 3:
        return path
    return ndimage.gaussian_filter1d(path, sigma, axis=0, mode="nearest")


def _unproject(camera: Camera, uv: np.ndarray, depth) -> np.ndarray:
    """World points at camera depth ``depth`` (one, or one per pixel) seen at pixels ``uv`` (n, 2)."""
    f, c = np.asarray(camera.focal, np.float64), np.asarray(camera.principal, np.float64)
    depth = np.broadcast_to(np.asarray(depth, np.float64), (len(uv),))[:, None]
    pc = np.concatenate([(uv - c) / f * depth, depth], axis=1)
    return np.asarray(camera.eye, np.float64) + pc @ np.asarray(camera.rotation, np.float64)


def _pixels_per_unit(camera: Camera, points: np.ndarray) -> float:
    """How many pixels a world unit spans at the mean camera depth of ``points`` (n, 3)."""
    return float(np.asarray(camera.pixel_scale(np.asarray(np.mean(np.asarray(camera.to_camera(points))[:, 2])))))


def _lay(polyline: np.ndarray, n: int) -> np.ndarray:
    """``n`` points evenly in arc length along a polyline."""
    seg = np.linalg.norm(np.diff(polyline, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    at = np.linspace(0.0, cum[-1], n)
    return np.stack([np.interp(at, cum, polyline[:, k]) for k in range(polyline.shape[1])], axis=1)


def strand_along(path_uv: np.ndarray, camera: Camera, layout: HairLayout, n_points: int,
                 head_depth: np.ndarray) -> np.ndarray:
    """Control points (n_points, 3) of a strand rooted on the scalp beside the path's start and
    running along the path at the depth of the head's centre, or, where the path crosses the
    head's image (a lock over the face, hair over the crown), just in front of the head: hair
    seen there is in front of it, and behind it the head would hide the strand. ``head_depth``
    is the head's camera depth at each pixel, infinite off the head (``head_hits``)."""
    centre = np.asarray(layout.head_center, np.float64)
    radius = float(layout.head_radius)
    depth = float(np.asarray(camera.to_camera(centre))[2])
    h, w = head_depth.shape
    px = np.clip(path_uv.astype(int), 0, (w - 1, h - 1))
    front = head_depth[px[:, 1], px[:, 0]] - FRONT_GAP * radius
    along = _unproject(camera, path_uv, np.minimum(depth, front))
    # The root: on the scalp, in the direction of the path's start seen from the head's centre
    # (over the head's image, the scalp just behind the start: a lock over the forehead hangs from
    # under the fringe it meets), turned a little towards the back (a lock leaves the scalp
    # behind the hairline it frames).
    out = along[0] - centre
    back = np.asarray(camera.rotation, np.float64)[2]  # the camera's z: away from the eye
    out = out / max(np.linalg.norm(out), 1e-9) + 0.35 * back
    root = centre + radius * out / np.linalg.norm(out)
    return _lay(np.concatenate([root[None], along]), n_points)


def free_strands(layout: HairLayout, hair: HairParams, camera: Camera, owner: np.ndarray) -> list[int]:
    """The strands that can move without the silhouette losing more than a few pixels, in the
    order to take them: hidden ones first (nothing in the picture changes), then those that
    show only over other hair, least shown first; the most particles first among equals (smoother
    along a long region). Of the hidden strands, the :data:`KEEP_HIDDEN` share of all strands
    that lies farthest back stays there: the back of the head must stay covered from other views."""
    real = np.nonzero(layout.real_strands)[0]
    shown = np.bincount(np.asarray(layout.strand)[owner[owner >= 0]], minlength=layout.n_strands)
    alone = exclusive_pixels(strand_paintings(layout, hair, camera), owner.shape)
    order = sorted(real, key=lambda s: (shown[s] > HIDDEN_PIXELS, int(shown[s]), -int(layout.size[s])))
    hidden = [s for s in order if shown[s] <= HIDDEN_PIXELS]
    depth = np.asarray(camera.to_camera(hair.points), np.float64)[..., 2]  # (strands, points)
    counts = np.asarray(layout.counts)
    mean_depth = {s: float(depth[s, :counts[s]].mean()) for s in hidden}
    keep = set(sorted(hidden, key=lambda s: -mean_depth[s])[:int(np.ceil(KEEP_HIDDEN * len(real)))])
    return [int(s) for s in order if s not in keep and alone[int(s)] <= ALONE_PIXELS]


def regrow(layout: HairLayout, hair: HairParams, camera: Camera, hair_mask: np.ndarray
           ) -> tuple[HairParams, Grown]:
    """``hair`` with hidden strands laid along the drawn hair that none covers, seen by
    ``camera`` at the size of ``hair_mask``; unchanged where there is none or no strand is free."""
    owner, _ = particle_footprints(layout, hair, camera)
    drawn = np.asarray(hair_mask, bool)
    px_per_unit = _pixels_per_unit(camera, np.asarray(layout.head_center)[None])  # how wide a typical strand looks
    regions = uncovered_regions(owner, drawn)
    reach_px = TUFT_REACH * float(layout.head_radius) * px_per_unit
    tufts = uncovered_tufts(owner, drawn, reach_px, regions)
    n_large, regions = len(regions), regions + tufts
    real = np.nonzero(layout.real_strands)[0]
    free = free_strands(layout, hair, camera, owner) if regions else []
    found = Grown(len(regions), int(sum(r.sum() for r in regions)), len(free))
    if not regions or not free:
        return hair, found
    covered = owner >= 0
    head_uv = np.asarray(camera.project(np.asarray(layout.head_center))[0], np.float64)
    head_depth, _ = head_hits(layout, camera)
    peak = float(np.max(np.asarray(width_profile(np.linspace(0, 1, 65), float(layout.shift_x)))))
    points = np.array(hair.points, np.float64)
    widths = np.array(hair.widths, np.float64)
    typical = float(np.median(widths[real])) * px_per_unit
    budget = min(MAX_GROWN, len(free))
    # Every region's lines first (a region with a line counts as covered for the next), then laid:
    # every region's first line before any region's branches, so a crown's spikes do not take
    # the strands a twin tail needs.
    firsts, branches = [], []
    for n, region in enumerate(regions):
        if len(firsts) >= budget:
            break
        if n < n_large:
            lines = branch_lines(region, covered, head_uv, reach_px, budget)
        else:  # a tuft: one line, and only where a strand from the scalp reaches it under drawn hair
            lines = [middle_line(region, covered, head_uv)]
        lines = [(n, _smooth(path, sigma=max(2.0, 0.05 * len(path))), thick)
                 for path, thick in lines if len(path) >= 4]
        if n >= n_large and lines:
            root = strand_along(lines[0][1], camera, layout, 2, head_depth)[0]
            root_uv = np.asarray(camera.project(jnp.asarray(root))[0], np.float64)
            if not runs_under(np.stack([root_uv, lines[0][1][0]]), drawn):
                lines = []
        if lines:
            firsts.append(lines[0])
            branches.extend(lines[1:])
            covered = covered | region
    used, laid_in, n_lines = [], set(), 0
    for n, path, thick in firsts + branches:
        if len(used) >= budget:
            break
        k = int(np.clip(np.ceil(thick / (1.5 * typical)), 1, MAX_ACROSS))
        k = min(k, budget - len(used))
        tangent = np.gradient(path, axis=0)
        normal = np.stack([-tangent[:, 1], tangent[:, 0]], axis=1)
        normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-9)
        lane = thick / k
        for j in range(k):
            s = free[len(used)]
            side = (j - 0.5 * (k - 1)) * lane
            c = int(layout.counts[s])
            points[s, :c] = strand_along(path + side * normal, camera, layout, c, head_depth)
            points[s, c:] = points[s, c - 1]
            # Lanes overlap a little: no gaps between them. At the strand's own depth: nearer than
            # the head's centre where it runs in front of the face.
            widths[s] = 1.3 * lane / _pixels_per_unit(camera, points[s, :c]) / peak
            used.append(s)
        laid_in.add(n)
        n_lines += 1
    if used:
        pts = settle(points, layout.counts, layout.head_center, float(layout.head_radius))
        points[used] = pts[used]
    dtype = hair.points.dtype
    grown = HairParams(jnp.asarray(points, dtype), jnp.asarray(widths, dtype))
    return grown, dataclasses.replace(found, strands=tuple(int(s) for s in used), regions=len(laid_in),
                                       lines=n_lines)
