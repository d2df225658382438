"""Tiles with bounded memory: which splats reach which 8x8 pixels, and whole images from them.

* :func:`bin_to_tiles` assigns items (splat or strip footprints, given as pixel bounding boxes)
  to 8x8-pixel tiles, front-most first, and cuts each tile's list into fixed-size chunks. It
  works like gsplat's intersection sort: each item emits at most ``span x span`` (tile, item)
  keys and one sort groups them by tile, so memory is O(items * span^2 + rows * chunk * 64),
  never items x pixels. Whatever the static sizes cannot hold is counted, never lost silently.
* :func:`splat` blends each chunk with :func:`~diffhair.render.composite.composite` and joins
  each tile's chunks into images (:func:`join_chunks`, :func:`join_top`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from .composite import AlphaFn, composite, top_weight_item

TILE = 8


@dataclass(frozen=True)
class TileGrid:
    width: int
    height: int
    tile: int = TILE

    @property
    def nx(self) -> int:
        return -(-self.width // self.tile)

    @property
    def ny(self) -> int:
        return -(-self.height // self.tile)

    @property
    def n_tiles(self) -> int:
        return self.nx * self.ny

    @property
    def pixels_per_tile(self) -> int:
        return self.tile * self.tile

    def tile_pixels(self, tiles: Int[Array, "a"]) -> tuple[Float[Array, "a p"], Float[Array, "a p"]]:
        """Pixel-centre coordinates (x, y) of every pixel of the given tiles."""
        p = np.arange(self.pixels_per_tile)
        x0 = (tiles % self.nx) * self.tile
        y0 = (tiles // self.nx) * self.tile
        x = x0[:, None] + (p % self.tile)[None, :] + 0.5
        y = y0[:, None] + (p // self.tile)[None, :] + 0.5
        return x.astype(jnp.float32), y.astype(jnp.float32)

    def gather(self, image: Float[Array, "h w *c"], tiles: Int[Array, "a"]) -> Float[Array, "a p *c"]:
        """Per-tile pixels of a full-size image (pixels past the image edge read its border)."""
        x, y = self.tile_pixels(tiles)
        xi = jnp.clip(x.astype(jnp.int32), 0, self.width - 1)
        yi = jnp.clip(y.astype(jnp.int32), 0, self.height - 1)
        return image[yi, xi]

    def scatter(self, values: Float[Array, "a p"], tiles: Int[Array, "a"], fill: float) -> Float[Array, "h w"]:
        """Assemble per-tile values into a full image; tiles not listed get ``fill``."""
        t, p = self.tile, self.pixels_per_tile
        grid = jnp.full((self.ny * t, self.nx * t), fill, values.dtype)
        x0 = (tiles % self.nx) * t
        y0 = (tiles // self.nx) * t
        x = x0[:, None] + (np.arange(p) % t)[None, :]
        y = y0[:, None] + (np.arange(p) // t)[None, :]
        # Unused list entries (tile -1) are sent past the grid and dropped.
        y = jnp.where(tiles[:, None] >= 0, y, self.ny * t)
        grid = grid.at[y, x].set(values, mode="drop")
        return grid[: self.height, : self.width]


class Bins(NamedTuple):
    """Tile lists cut into fixed-size chunks ("rows"): a tile with c items owns ceil(c / chunk)
    consecutive rows, front chunk first. Rows are what the compositor blends; the chunks of a
    tile are joined afterwards (blending is associative), so padding costs at most one partial
    chunk per tile instead of every tile padded to the fullest one."""

    tiles: Int[Array, "a"]  # active tile ids, -1 past the last
    row_items: Int[Array, "m k"]  # item ids front to back, -1 for empty slots
    row_tile: Int[Array, "m"]  # tile of each row, -1 for unused rows
    tile_rows: Int[Array, "a j"]  # rows of each active tile front to back, -1 past its last
    row_tile_slot: Int[Array, "m"]  # each row's place a * j + chunk in tile_rows, -1 if unlisted
    dropped_items: Int[Array, ""]  # (tile, item) pairs that found no row
    dropped_tiles: Int[Array, ""]  # active tiles over max_tiles
    clipped_items: Int[Array, ""]  # items whose footprint spans more than span x span tiles
    max_count: Int[Array, ""]  # the fullest tile's item count
    pairs: Int[Array, ""]  # (tile, item) pairs
    rows_used: Int[Array, ""]  # rows needed (may exceed max_rows)
    active: Int[Array, ""]  # tiles with any item


def bin_to_tiles(lo: Float[Array, "n 2"], hi: Float[Array, "n 2"], front_to_back: Int[Array, "n"],
                 grid: TileGrid, *, chunk: int, max_rows: int, max_tiles: int, max_chunks: int,
                 span: int) -> Bins:
    """Chunked tile lists for items with pixel bounding boxes [lo, hi], ``front_to_back`` giving
    the item ids nearest first. Items with an empty box (hi < lo) take no tile. Whatever does not
    fit the static sizes is counted, never silently lost."""
    n = lo.shape[0]
    lo, hi = jax.lax.stop_gradient(lo), jax.lax.stop_gradient(hi)
    t = grid.tile
    tlo = jnp.maximum(jnp.floor(lo / t).astype(jnp.int32), 0)
    thi = jnp.minimum(jnp.floor(hi / t).astype(jnp.int32), jnp.array([grid.nx - 1, grid.ny - 1]))
    ext = thi - tlo + 1  # tiles covered on each axis (<= 0: off screen or empty)
    clipped = jnp.sum(jnp.any(ext > span, axis=1) & jnp.all(ext > 0, axis=1))
    rank = jnp.zeros(n, jnp.int32).at[front_to_back].set(jnp.arange(n, dtype=jnp.int32))
    off = np.arange(span * span)
    ox, oy = off % span, off // span
    valid = (ox[None, :] < ext[:, :1]) & (oy[None, :] < ext[:, 1:])
    tile_id = (tlo[:, 1:] + oy[None, :]) * grid.nx + tlo[:, :1] + ox[None, :]
    keys = jnp.sort(jnp.where(valid, tile_id * n + rank[:, None], grid.n_tiles * n).reshape(-1))
    item = front_to_back[jnp.minimum(keys % n, n - 1)]
    bounds = jnp.searchsorted(keys // n, jnp.arange(grid.n_tiles + 1, dtype=keys.dtype))
    start, count = bounds[:-1], bounds[1:] - bounds[:-1]

    # Only listed tiles get rows; a tile keeps at most max_chunks chunks.
    tiles = jnp.nonzero(count > 0, size=max_tiles, fill_value=-1)[0].astype(jnp.int32)
    listed = jnp.zeros(grid.n_tiles, bool).at[tiles].set(True, mode="drop")
    kept = jnp.where(listed, jnp.minimum(count, max_chunks * chunk), 0)
    chunks = -(-kept // chunk)
    row0 = jnp.cumsum(chunks) - chunks  # tile t owns rows [row0[t], row0[t] + chunks[t])
    rows_used = jnp.sum(chunks)
    r = jnp.arange(max_rows)
    row_tile = jnp.clip(jnp.searchsorted(row0 + chunks, r, side="right"), 0, grid.n_tiles - 1)
    row_tile = jnp.where(r < rows_used, row_tile, -1)
    tsafe = jnp.maximum(row_tile, 0)
    pos = (r - row0[tsafe])[:, None] * chunk + np.arange(chunk)[None, :]
    ok = (row_tile[:, None] >= 0) & (pos < kept[tsafe][:, None])
    row_items = jnp.where(ok, item[jnp.minimum(start[tsafe][:, None] + pos, item.shape[0] - 1)], -1)

    tt = jnp.maximum(tiles, 0)
    jj = np.arange(max_chunks)[None, :]
    tile_rows = row0[tt][:, None] + jj
    tile_rows = jnp.where((tiles[:, None] >= 0) & (jj < chunks[tt][:, None]) & (tile_rows < max_rows), tile_rows, -1)
    tile_pos = jnp.full(grid.n_tiles, -1, jnp.int32).at[tiles].set(jnp.arange(max_tiles, dtype=jnp.int32), mode="drop")
    row_slot = jnp.where(row_tile >= 0, tile_pos[tsafe] * max_chunks + (r - row0[tsafe]), -1)
    row_slot = jnp.where(tile_pos[tsafe] >= 0, row_slot, -1)
    # Pairs that no row holds: past a tile's max_chunks, in unlisted tiles, or in rows past max_rows.
    in_rows = jnp.sum(jnp.where(row_items >= 0, 1, 0))
    dropped = jnp.sum(count) - in_rows
    active = jnp.sum(count > 0)
    i32 = lambda x: jnp.asarray(x, jnp.int32)  # noqa: E731
    return Bins(tiles, i32(row_items), i32(row_tile), i32(tile_rows), i32(row_slot), i32(dropped),
                i32(jnp.maximum(active - max_tiles, 0)), i32(clipped), i32(jnp.max(count)),
                i32(jnp.sum(count)), i32(rows_used), i32(active))


def splat(alpha_fn: AlphaFn, items: dict, features: Float[Array, "n f"], bins: Bins, grid: TileGrid,
          maps: dict, consts: dict, slopes: Float[Array, "n k"] | None = None,
          top: bool = False, grad_maps: tuple[str, ...] = ()) -> tuple[Float[Array, "f h w"], Float[Array, "h w"], Int[Array, "h w"] | None]:
    """Blend every tile's items into full images: premultiplied feature sums (f, h, w), the
    transmittance left (h, w) and, with ``top``, the item of the largest weight at each pixel
    (-1 where none; no gradient). ``maps`` are per-pixel images (h, w) that ``alpha_fn`` reads
    by name, constants but for those named in ``grad_maps``; ``consts`` are scalar constants;
    with ``slopes`` the first k features are interpolated per pixel (see :func:`composite`)."""
    x, y = grid.tile_pixels(bins.row_tile)
    dtype = features.dtype
    pix = {"x": x.astype(dtype), "y": y.astype(dtype)}
    pix.update({k: grid.gather(v, bins.row_tile) for k, v in maps.items()})
    pix.update(consts)
    out = composite(alpha_fn, items, features, bins.row_items, pix, slopes=slopes, top=top, pixel_grads=grad_maps)
    color, trans = out[:2]  # (m, f, p), (m, p)
    c_tile, t_tile = join_chunks(color, trans, bins.tile_rows, bins.row_tile_slot)
    images = jnp.stack([grid.scatter(c_tile[:, i], bins.tiles, 0.0) for i in range(c_tile.shape[1])])
    top_image = None
    if top:
        best = join_top(out[2], trans, bins.tile_rows)
        top_image = grid.scatter(best, bins.tiles, -1)
    return images, grid.scatter(t_tile, bins.tiles, 1.0), top_image


@jax.custom_vjp
def join_chunks(color: Float[Array, "m f p"], trans: Float[Array, "m p"], tile_rows: Int[Array, "a j"],
                row_slot: Int[Array, "m"]) -> tuple[Float[Array, "a f p"], Float[Array, "a p"]]:
    """Join each tile's chunk composites front to back: C = C_0 + T_0 (C_1 + T_1 (...)),
    T = T_0 T_1 ... ``row_slot[r]`` is row r's place ``a * j_max + j`` in ``tile_rows``.

    Written with gathers only, forward and backward: autodiff would transpose the gathers into
    scatter-adds, which are slow on the CPU.
    """
    return _join_fwd(color, trans, tile_rows, row_slot)[0]


def _chunks(tile_rows):
    """The loop over a tile's chunks, front first: each step reads chunk j of every tile (its row,
    and whether the tile has one). A scan, so the program holds one step whatever ``max_chunks``
    is (unrolled, the join was a third of the gradient's compiled kernels)."""
    return jnp.maximum(tile_rows, 0).T, (tile_rows >= 0).T


def _join_fwd(color, trans, tile_rows, row_slot):
    # Each chunk's weighted colour is added one step after it is made: within one step XLA fuses
    # ``acc + T c`` into a multiply-add that rounds once, where the unrolled loop this replaced
    # rounded the product and then the sum. So the join is, bit for bit, what it was
    # (tests/test_splat_reference.py); a fit is a long walk that last bits redirect.
    def step(acc, xs):
        acc_c, acc_t, pending = acc
        rows, has = xs
        out = acc_t  # the transmittance in front of this chunk
        acc_c = acc_c + pending
        pending = acc_t[:, None] * jnp.where(has[:, None, None], color[rows], 0.0)
        acc_t = acc_t * jnp.where(has[:, None], trans[rows], 1.0)
        return (acc_c, acc_t, pending), out

    a, j_max = tile_rows.shape
    zeros = jnp.zeros((a,) + color.shape[1:], color.dtype)
    init = (zeros, jnp.ones((a,) + trans.shape[1:], trans.dtype), zeros)
    # One step more, over no chunk, adds the last chunk's colour.
    rows = jnp.concatenate([tile_rows, jnp.full((a, 1), -1, tile_rows.dtype)], axis=1)
    (acc_c, acc_t, _), prefix = jax.lax.scan(step, init, _chunks(rows))
    return (acc_c, acc_t), (color, trans, tile_rows, row_slot, jnp.moveaxis(prefix[:j_max], 0, 1))


def _join_bwd(res, cot):
    color, trans, tile_rows, row_slot, prefix = res  # prefix (a, j, p)
    g_c, g_t = cot  # (a, f, p), (a, p)
    a, j_max = tile_rows.shape

    # Walk back over chunks: behind = colour composited behind chunk j (c_j + T_j behind_j, its
    # two terms carried to the next step and added there, as in the forward), suffix = T behind it.
    # (The sums below may still be fused into multiply-adds: the cotangents match the unrolled
    # loop's to float32 rounding, not always to the bit.)
    def step(acc, xs):
        c_next, shaded_next, suffix = acc
        rows, has, pre = xs
        behind = c_next + shaded_next
        c_j = jnp.where(has[:, None, None], color[rows], 0.0)
        t_j = jnp.where(has[:, None], trans[rows], 1.0)
        # dC/dT_j = prefix_j * behind_j; dT/dT_j = prefix_j * suffix_j
        d = pre * (jnp.sum(g_c * behind, axis=1) + g_t * suffix)
        return (c_j, t_j[:, None] * behind, t_j * suffix), d

    rows, has = _chunks(tile_rows)
    init = (jnp.zeros_like(g_c), jnp.zeros_like(g_c), jnp.ones_like(g_t))
    _, d_trans = jax.lax.scan(step, init, (rows, has, jnp.moveaxis(prefix, 1, 0)), reverse=True)
    d_trans = jnp.moveaxis(d_trans, 0, 1)  # (a, j, p)
    slot = jnp.maximum(row_slot, 0)
    live = (row_slot >= 0)[:, None]
    tile_of_row = slot // j_max
    pre = prefix.reshape(a * j_max, -1)[slot]  # (m, p)
    g_color = jnp.where(live[:, None], pre[:, None] * g_c[tile_of_row], 0.0)
    g_trans = jnp.where(live, d_trans.reshape(a * j_max, -1)[slot], 0.0)
    return g_color, g_trans, None, None


join_chunks.defvjp(_join_fwd, _join_bwd)


def join_top(keys: Int[Array, "m p"], trans: Float[Array, "m p"], tile_rows: Int[Array, "a j"]) -> Int[Array, "a p"]:
    """Each tile's item of the largest weight over its chunks (-1 for none): a chunk's weights
    are relative to its own start, so they are scaled by the transmittance in front of it."""
    trans = jax.lax.stop_gradient(trans)

    def step(acc, xs):
        prefix, w, item = acc
        rows, has = xs
        weight, best = top_weight_item(keys[rows])
        cand = jnp.where(has[:, None], prefix * weight.astype(trans.dtype), 0.0)
        take = cand > w
        prefix = prefix * jnp.where(has[:, None], trans[rows], 1.0)
        return (prefix, jnp.where(take, cand, w), jnp.where(take, best, item)), None

    shape = (tile_rows.shape[0],) + trans.shape[1:]
    init = (jnp.ones(shape, trans.dtype), jnp.zeros(shape, trans.dtype), jnp.full(shape, -1, jnp.int32))
    (_, _, item), _ = jax.lax.scan(step, init, _chunks(tile_rows))
    return item
