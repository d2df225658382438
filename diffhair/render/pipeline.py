"""The differentiable renderer: the paper's passes as one short pipeline (SPEC 2).

    particles -> splats -> tile lists -> composite (reference ids, N.L, depth)
              -> Sobel outline  |  toon ramp (deferred)  |  specular groups -> strips -> zigzag
              -> composite: body, hair diffuse, highlight strips, outlines

Draw order comes from :func:`diffhair.order.draw_order` on the host; everything else is one
jitted function of (layout, params, camera, sharpness, order) whose shapes are fixed by a
:class:`RenderConfig` and the layout's sizes, so it compiles once per image size and model size
(models padded to one size by :func:`diffhair.model.pad_model` share the compile).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, replace
from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from ..camera import Camera
from ..errors import DiffhairError
from ..model import (HairLayout, HairParams, ShadingParams, particles, particles_jit, root_fade, segment_ends,
                     simplex_vertices)
from ..order import draw_order
from ..constants import COVERAGE_CUT, FAR, ID_STEP, STRIP_DEPTH_TOLERANCE, max_groups
from .highlight import link_groups, specular_groups, strip_segments, zigzag_alpha
from .outline import sobel_outline
from .shade import toon_ramp
from .splat import Body, capsule_alpha, project_segments
from .tiles import TILE, TileGrid, bin_to_tiles, splat


class Sharpness(eqx.Module):
    """How soft the renderer is: soft for fitting (wide edges carry gradients far), hard to
    match the OpenGL render. All are arrays, so annealing never recompiles."""

    aa_px: Float[Array, ""]  # splat and strip edge width, pixels
    opacity: Float[Array, ""]  # splat opacity (< 1)
    ramp: Float[Array, ""]  # toon-ramp step width in N.L
    outline: Float[Array, ""]  # Sobel threshold step width
    specular: Float[Array, ""]  # specular membership step width
    occlusion: Float[Array, ""]  # depth-test step width, world units

    @staticmethod
    def of(s: float, dtype=jnp.float32) -> "Sharpness":
        """Interpolate (geometrically) from soft (s=0) to hard (s=1)."""
        soft = dict(aa_px=2.5, opacity=0.9, ramp=0.2, outline=0.4, specular=0.08, occlusion=0.15)
        hard = dict(aa_px=0.7, opacity=0.99, ramp=0.02, outline=0.08, specular=0.005, occlusion=0.02)
        mix = {k: soft[k] ** (1 - s) * hard[k] ** s for k in soft}
        mix["opacity"] = soft["opacity"] + s * (hard["opacity"] - soft["opacity"])
        return Sharpness(**{k: jnp.asarray(v, dtype) for k, v in mix.items()})

    @staticmethod
    def soft(dtype=jnp.float32) -> "Sharpness":
        return Sharpness.of(0.0, dtype)

    @staticmethod
    def hard(dtype=jnp.float32) -> "Sharpness":
        return Sharpness.of(1.0, dtype)


@dataclass(frozen=True)
class RenderConfig:
    """Static sizes: the image and the bounded tile scheme (see :mod:`diffhair.render.tiles`).
    :meth:`Renderer.plan` fits them to a view."""

    width: int
    height: int
    chunk: int = 16  # splats per row
    max_rows: int = 2048
    max_tiles: int = 1024  # tiles with any splat
    max_chunks: int = 12  # rows per tile: at most max_chunks * chunk splats over one tile
    span: int = 6  # tiles a splat may cover per axis
    max_groups: int = 256  # merged specular points
    strip_chunk: int = 4
    strip_max_rows: int = 256
    strip_max_tiles: int = 256
    strip_max_chunks: int = 4
    strip_span: int = 16


class Layers(NamedTuple):
    composite: Float[Array, "h w 4"]  # straight RGBA
    hair: Float[Array, "h w 4"]  # the composite's colour, alpha = visible hair coverage
    coverage: Float[Array, "h w"]
    outline: Float[Array, "h w"]  # 1 = ink
    highlight: Float[Array, "h w"]  # 1 = highlight
    diffuse: Float[Array, "h w 3"]  # toon tones of the hair
    depth: Float[Array, "h w"]  # camera depth of the hair, 0 where none
    reference: Float[Array, "h w 6"]  # faded ids (4), hair coverage, visible body
    strand: Int[Array, "h w"]  # the topmost strand at each pixel, -1 where none
    stats: dict


def _splat_features(layout: HairLayout, parts, shading: ShadingParams, nxt):
    """Per segment splat: N.L and the faded strand identity (4); and the change of N.L along the
    segment (N.L is interpolated per pixel, so tone boundaries are smooth curves)."""
    ids = jnp.asarray(layout.ids / ID_STEP, parts.position.dtype)[jnp.asarray(layout.strand)]
    faded = ids * root_fade(parts.t)[:, None]
    ndotl = parts.normal @ shading.light_direction
    return jnp.concatenate([ndotl[:, None], faded], axis=1), (ndotl[nxt] - ndotl)[:, None]


def _hair_bins(layout, config, parts, camera, sharp, order):
    items, lo, hi = project_segments(parts, jnp.asarray(segment_ends(layout)), camera, sharp.aa_px)
    front_to_back = jnp.asarray(order, jnp.int32)[::-1]
    bins = bin_to_tiles(lo, hi, front_to_back, TileGrid(config.width, config.height), chunk=config.chunk,
                        max_rows=config.max_rows, max_tiles=config.max_tiles, max_chunks=config.max_chunks,
                        span=config.span)
    return items, bins


def _strip_bins(layout, config, parts, shading, camera, sharp):
    groups = specular_groups(layout, parts, shading, sharp.specular, config.max_groups)
    links = link_groups(layout, groups, shading.link_distance)
    items, lo, hi = strip_segments(groups, links, camera, shading, sharp.aa_px)
    bins = bin_to_tiles(lo, hi, jnp.arange(config.max_groups, dtype=jnp.int32),
                        TileGrid(config.width, config.height), chunk=config.strip_chunk,
                        max_rows=config.strip_max_rows, max_tiles=config.strip_max_tiles,
                        max_chunks=config.strip_max_chunks, span=config.strip_span)
    return groups, links, items, bins, _tiles_spanned(lo, hi)


def _tiles_spanned(lo, hi):
    """The most tiles a footprint spans on either axis (its bounding box [lo, hi] in pixels)."""
    ext = jnp.where(jnp.all(hi >= lo, axis=1), jnp.max(hi - lo, axis=1), 0.0)
    return jnp.ceil(jnp.max(ext) / TILE).astype(jnp.int32) + 1


def render_layers(layout: HairLayout, config: RenderConfig, hair: HairParams, shading: ShadingParams,
                  camera: Camera, sharp: Sharpness, order) -> Layers:
    """All layers of one view. ``order``: particle indices back to front (host-computed)."""
    grid = TileGrid(config.width, config.height)
    parts = particles(layout, hair)
    dtype = parts.position.dtype

    # Body (head sphere, neck and shoulders): coverage, depth and cel tone per pixel.
    body_cov, body_depth, body_normal = Body.maps(camera, layout.head_center, layout.head_radius, sharp.aa_px,
                                                  layout.body)
    skin = toon_ramp(body_normal @ shading.light_direction, shading.skin_thresholds, shading.skin_colors, sharp.ramp)

    # Passes 1 and 2 share one composite: reference identities, N.L (deferred diffuse), depth.
    items, bins = _hair_bins(layout, config, parts, camera, sharp, order)
    feats, slopes = _splat_features(layout, parts, shading, jnp.asarray(segment_ends(layout)))
    sums, trans, top = splat(capsule_alpha, items, feats, bins, grid, {"zbody": body_depth, "body": body_cov},
                             {"aa": sharp.aa_px, "zsoft": sharp.occlusion, "opacity": sharp.opacity},
                             slopes=slopes, top=True)
    coverage = 1.0 - trans
    has = coverage > 1e-4
    inv = jnp.where(has, 1.0 / jnp.where(has, coverage, 1.0), 0.0)
    ndotl = sums[0] * inv
    # The depth layer is the topmost splat's: which splat is discrete, its depth differentiable.
    depth = jnp.where(top >= 0, items["z"][jnp.maximum(top, 0)], 0.0)
    diffuse = toon_ramp(ndotl, shading.hair_thresholds, shading.hair_colors, sharp.ramp)

    # Silhouettes: Sobel on the soft reference buffer, with every strand boundary inked.
    body_visible = body_cov * (1.0 - coverage)
    reference = jnp.concatenate([sums[1:5], coverage[None], body_visible[None]], axis=0)  # (6, h, w)
    shown = jnp.maximum(top, 0)
    strand = jnp.where(top >= 0, jnp.asarray(layout.strand)[shown], -1)
    colours = jnp.argmax(jnp.asarray(layout.ids) @ jnp.asarray(simplex_vertices()).T, axis=1)
    fade = jnp.where(top >= 0, root_fade(parts.t)[shown], 0.0) * coverage
    ink = sobel_outline(reference, shading.outline_threshold, sharp.outline, strand,
                        colours[jnp.maximum(strand, 0)], fade)

    # Pass 3: specular groups -> linked strips -> zigzag texture, on the hair only.
    groups, links, s_items, s_bins, _ = _strip_bins(layout, config, parts, shading, camera, sharp)
    zhair = jnp.where(coverage > COVERAGE_CUT, depth, FAR)
    _, s_trans, _ = splat(zigzag_alpha, s_items, jnp.ones((config.max_groups, 1), dtype), s_bins, grid,
                          {"zhair": zhair}, {"aa": sharp.aa_px, "zsoft": sharp.occlusion,
                                             "ztol": jnp.asarray(STRIP_DEPTH_TOLERANCE * layout.head_radius, dtype)},
                          grad_maps=("zhair",))
    highlight = (1.0 - s_trans) * coverage

    # Composite, premultiplied: body, hair diffuse, highlight strips, outlines on top.
    rgb = skin * body_cov[..., None]
    alpha = body_cov
    rgb, alpha = _over(diffuse, coverage, rgb, alpha)
    spec_rgb = jnp.broadcast_to(shading.spec_color * shading.light_color, rgb.shape)
    rgb, alpha = _over(spec_rgb, highlight, rgb, alpha)
    rgb, alpha = _over(jnp.broadcast_to(shading.outline_color, rgb.shape), ink, rgb, alpha)
    straight = rgb / jnp.maximum(alpha, 1e-6)[..., None]
    comp = jnp.concatenate([straight, alpha[..., None]], axis=-1)
    hair_layer = jnp.concatenate([straight, coverage[..., None]], axis=-1)

    stats = {
        "dropped_splats": bins.dropped_items, "dropped_tiles": bins.dropped_tiles,
        "clipped_splats": bins.clipped_items, "max_tile_count": bins.max_count, "tile_pairs": bins.pairs,
        "rows_used": bins.rows_used, "active_tiles": bins.active,
        "dropped_strip_segments": s_bins.dropped_items + s_bins.clipped_items,
        "dropped_strip_tiles": s_bins.dropped_tiles, "dropped_groups": groups.dropped,
        "groups": jnp.sum(groups.valid), "links": jnp.sum(links.succ >= 0),
    }
    return Layers(comp, hair_layer, coverage, ink, highlight, diffuse, depth, jnp.moveaxis(reference, 0, -1),
                  strand, stats)


def probe_sizes(layout: HairLayout, config: RenderConfig, hair: HairParams, shading: ShadingParams,
                camera: Camera, sharp: Sharpness, order) -> dict:
    """The static sizes one view needs (binning only, no compositing)."""
    parts = particles(layout, hair)
    _, bins = _hair_bins(layout, config, parts, camera, sharp, order)
    groups, _, _, s_bins, strip_span = _strip_bins(layout, config, parts, shading, camera, sharp)
    return {"rows": bins.rows_used, "tiles": bins.active, "max_count": bins.max_count,
            "clipped": bins.clipped_items, "groups": jnp.sum(groups.valid) + groups.dropped,
            "strip_rows": s_bins.rows_used, "strip_tiles": s_bins.active, "strip_max_count": s_bins.max_count,
            "strip_clipped": s_bins.clipped_items, "strip_span": strip_span}


def _tile_pixels(grid: TileGrid, tiles, dtype) -> dict:
    x, y = grid.tile_pixels(tiles)
    return {"x": x.astype(dtype), "y": y.astype(dtype)}


def _over(src_rgb, src_a, dst_rgb, dst_a):
    a = src_a[..., None]
    return src_rgb * a + dst_rgb * (1.0 - a), src_a + dst_a * (1.0 - src_a)


OVERFLOW_KEYS = ("dropped_splats", "clipped_splats", "dropped_strip_segments", "dropped_groups")


def overflow(stats: dict) -> int:
    """Total contributions dropped by any capacity (must be 0 for a faithful render)."""
    return int(sum(int(stats[k]) for k in OVERFLOW_KEYS))


def _larger(a: RenderConfig, b: RenderConfig) -> RenderConfig:
    """Field-wise maximum of two configs' sizes."""
    sizes = {f: max(getattr(a, f), getattr(b, f)) for f in ("max_rows", "max_tiles", "max_chunks", "span",
                                                          "max_groups", "strip_max_rows", "strip_max_tiles",
                                                          "strip_max_chunks", "strip_span")}
    return replace(a, **sizes)


#: Largest image the JAX renderer makes (docs/limits.md: 4096 x 4096 peaked at 4.1 GB), and
#: what a pixel costs it, about, at large sizes.
MAX_PIXELS = 4096 * 4096
BYTES_PER_PIXEL = 250
#: What a render's tile rows cost, per pixel slot of a row (measured: peak memory grows by 16 to
#: 18 bytes for each slot as strands widen; docs/limits.md), and the most one render may plan:
#: past it the renderer refuses rather than be killed (DIFFHAIR_MAX_GB sets it).
BYTES_PER_ROW_SLOT = 18
MAX_BYTES = 4 << 30


def pixel_slots(config: RenderConfig) -> int:
    """The pixel slots of a plan's rows: each (splat, tile) pair holds one for each tile pixel."""
    return (config.max_rows * config.chunk + config.strip_max_rows * config.strip_chunk) * TILE * TILE


def estimated_bytes(config: RenderConfig) -> int:
    """Memory one render of these static sizes needs beyond the JAX runtime, about: the rows'
    pixel slots (splats x tile pixels) and the full-size images."""
    return int(BYTES_PER_ROW_SLOT * pixel_slots(config) + BYTES_PER_PIXEL * config.width * config.height)


def memory_limit() -> int:
    import os

    try:
        return int(float(os.environ["DIFFHAIR_MAX_GB"]) * 2**30)
    except (KeyError, ValueError):
        return MAX_BYTES


def check_memory(config: RenderConfig, what: str = "JAX renderer") -> None:
    """Refuse, in one line, a plan past :func:`memory_limit`."""
    need, limit = estimated_bytes(config), memory_limit()
    if need > limit:
        raise DiffhairError(
            f"{what}: this view needs about {need / 2**30:.1f} GiB ({config.max_rows * config.chunk:,} splat-tile "
            f"pairs: strands very wide on screen), over the {limit / 2**30:.1f} GiB limit (DIFFHAIR_MAX_GB); render "
            f"with --backend gl, smaller, or with narrower strands")

def splat_extents(layout: HairLayout, hair: HairParams, camera: Camera, aa_px) -> Float[Array, "n 2"]:
    """Every segment splat's screen extent in pixels (negative where it is culled): the span a
    plan needs."""
    _, lo, hi = project_segments(particles(layout, hair), jnp.asarray(segment_ends(layout)), camera, aa_px)
    return hi - lo


# Module-level jits: every Renderer of the same sizes reuses one compile (and the host's planning
# runs compiled too: op by op, each of its operations compiled alone for every model size).
_render_jit = jax.jit(render_layers, static_argnums=1)
_probe_jit = jax.jit(probe_sizes, static_argnums=1)
_extents_jit = jax.jit(splat_extents)


class Renderer:
    """Renders one model at one image size: plans the static sizes from the first view and
    compiles once, computes the draw order on the host for every call, and, when a later view
    needs more room, plans again (one recompile) rather than drop anything; with
    ``grow=False`` (or a given config) it warns instead."""

    def __init__(self, layout: HairLayout, width: int, height: int, *, config: RenderConfig | None = None,
                 grow: bool | None = None):
        if width * height > MAX_PIXELS:
            raise DiffhairError(f"JAX renderer: {width}x{height} is over its {MAX_PIXELS:,} pixel limit (about "
                                f"{MAX_PIXELS * BYTES_PER_PIXEL / 2**30:.0f} GiB at that size); render smaller, or "
                                f"with --backend gl")
        self.layout = layout
        self.config = config or RenderConfig(width, height)
        self._planned = config is not None
        self.grow = (config is None) if grow is None else grow
        self._render = _render_jit
        self._particles = particles_jit
        self._probe = _probe_jit

    def grid_tiles(self) -> int:
        """Tiles in the image (the most any capacity needs)."""
        return TileGrid(self.config.width, self.config.height).n_tiles

    def order(self, hair: HairParams, camera: Camera) -> np.ndarray:
        pos = np.asarray(self._particles(self.layout, hair).position)
        return draw_order(self.layout, pos, np.asarray(camera.eye)).astype(np.int32)

    def plan(self, hair: HairParams, shading: ShadingParams, camera: Camera, sharp: Sharpness,
             headroom: float = 1.1) -> RenderConfig:
        """Static sizes that fit this view with ``headroom`` to spare (for views and fits nearby)."""
        c = self.config
        n_tiles = TileGrid(c.width, c.height).n_tiles
        roomy = replace(c, max_rows=1, max_tiles=n_tiles, max_chunks=-(-self.layout.n_particles // c.chunk),
                        span=max(c.span, self._span_needed(hair, camera, sharp)),
                        strip_span=max(c.strip_span, TileGrid(c.width, c.height).nx, TileGrid(c.width, c.height).ny),
                        max_groups=max_groups(self.layout.n_strands), strip_max_rows=1, strip_max_tiles=n_tiles,
                        strip_max_chunks=-(-max_groups(self.layout.n_strands) // c.strip_chunk))
        st = {k: int(v) for k, v in self._probe(self.layout, roomy, hair, shading, camera, sharp,
                                          self.order(hair, camera)).items()}
        up = lambda x, m=1: int(m * math.ceil(max(x, 1) * headroom / m))  # noqa: E731
        most = max(TileGrid(c.width, c.height).nx, TileGrid(c.width, c.height).ny)  # no footprint spans more
        return replace(c, max_rows=up(st["rows"], 16), max_tiles=min(up(st["tiles"], 16), n_tiles),
                       max_chunks=-(-up(st["max_count"]) // c.chunk), span=min(roomy.span + 1, most),
                       max_groups=up(st["groups"], 16), strip_max_rows=up(st["strip_rows"], 8),
                       strip_max_tiles=min(up(st["strip_tiles"], 8), n_tiles),
                       strip_max_chunks=-(-up(st["strip_max_count"]) // c.strip_chunk),
                       strip_span=max(c.strip_span, st["strip_span"] + 1))

    def plan_views(self, views, sharp: Sharpness) -> RenderConfig:
        """Fix the static sizes to cover every (hair, shading, camera) in ``views`` before the
        first compile, so a known workload never recompiles."""
        configs = [self.plan(h, s, c, sharp) for h, s, c in views]
        config = configs[0]
        for other in configs[1:]:
            config = _larger(config, other)
        check_memory(config)
        self.config, self._planned = config, True
        return config

    def _span_needed(self, hair, camera, sharp) -> int:
        ext = np.asarray(_extents_jit(self.layout, hair, camera, sharp.aa_px))
        ext = ext[np.all(ext > 0, axis=1)]
        grid = TileGrid(self.config.width, self.config.height)
        return min(int(np.ceil(ext.max() / TILE)) + 1, max(grid.nx, grid.ny)) if len(ext) else 2

    def __call__(self, hair: HairParams, shading: ShadingParams, camera: Camera,
                 sharp: Sharpness | None = None, order: np.ndarray | None = None) -> Layers:
        sharp = Sharpness.hard() if sharp is None else sharp
        if not self._planned:
            self.config = self.plan(hair, shading, camera, sharp)
            self._planned = True
            check_memory(self.config)
        if order is None:
            order = self.order(hair, camera)
        layers = self._render(self.layout, self.config, hair, shading, camera, sharp, order)
        dropped = overflow(layers.stats)
        if dropped and self.grow:
            self.config = _larger(self.config, self.plan(hair, shading, camera, sharp))
            check_memory(self.config)
            layers = self._render(self.layout, self.config, hair, shading, camera, sharp, order)
            dropped = overflow(layers.stats)
        if dropped:
            warnings.warn(f"diffhair renderer: {dropped} contributions dropped by tile capacities "
                          f"({ {k: int(layers.stats[k]) for k in OVERFLOW_KEYS} }); raise RenderConfig capacities",
                          RuntimeWarning, stacklevel=2)
        return layers
