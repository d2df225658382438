"""The compositor: each tile's list of splats blended front to back, ``C += T a f``,
``T *= 1 - a``, with a hand-written backward pass.

A list slot's opacity over its tile's 64 pixels comes from an ``alpha_fn`` (the segment splat's
footprint, a highlight strip's); features may be interpolated along a splat (``slopes``), and the
item of the largest weight at each pixel is kept (``top``), for the outline's strand boundaries.

XLA on the CPU fuses cheap elementwise work into every consumer that reads it, so a scan over the
slots that updates several images computes each footprint again for each image. Here a slot loop
writes the footprints into a buffer (what a loop writes, XLA keeps in memory), and the blend is
then products over the slots and small matrix products. The backward pass runs over blocks of
:data:`BLOCK_ROWS` rows, vectorised over a block's slots, and scatters all of a slot's cotangents
in one row. (Measured against the slot-by-slot scan it replaced: docs/performance.md.)
"""

from __future__ import annotations

from functools import partial
from typing import Callable

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, Int

#: The topmost item at a pixel is the one of the largest weight T alpha, kept through the blend
#: as one int32 key: the weight in 1/4095 steps above the item's index (items < 2^18).
_INDEX_BITS = 18
_WEIGHT_STEPS = 4095.0
_NO_TOP = (1 << _INDEX_BITS) - 1  # weight 0: nothing


def top_key(weight, item):
    """The key whose maximum over a pixel's list slots names its item of the largest weight."""
    return (weight * _WEIGHT_STEPS).astype(jnp.int32) * (1 << _INDEX_BITS) + item


def top_weight_item(key):
    """A key's weight (in 1/4095 steps) and item (-1 where the weight is 0)."""
    weight = key >> _INDEX_BITS
    return weight, jnp.where(weight > 0, key & _NO_TOP, -1)


#: ``alpha_fn(item, pixels)``: the opacity of list slots over their tiles' pixels, or
#: ``(alpha, t)`` where features are interpolated along the splat (see :func:`composite`).
AlphaFn = Callable[[dict, dict], Float[Array, "*a p"] | tuple[Float[Array, "*a p"], Float[Array, "*a p"]]]

#: Rows the backward pass takes at a time: a block's per-slot values (rows x slots x 64 pixels)
#: stay in the CPU's cache between the steps that read them.
BLOCK_ROWS = 32


def composite(alpha_fn: AlphaFn, items: dict, features: Float[Array, "n f"], lists: Int[Array, "a k"],
              pixels: dict, *, slopes: Float[Array, "n s"] | None = None, top: bool = False,
              pixel_grads: tuple[str, ...] = ()) -> tuple:
    """Front-to-back composite of each row's list of items (``lists``, -1 for an empty slot).

    ``alpha_fn(item, pixels)`` gives the opacity of list slots over their rows' pixels, from
    ``item`` (each leaf of ``items`` gathered to the slots' shape) and per-row pixel values
    (``pixels``' (a, p) leaves, broadcast to the slots; scalars as they are). With ``slopes`` it
    returns ``(alpha, t)`` instead, and the first s features of a slot take the value
    ``feature + t * slope`` at each pixel. It may carry a hand-written
    ``alpha_fn.vjp(item, pixels) -> (outputs, back)`` in the form ``jax.vjp`` returns, for the
    backward pass; otherwise ``jax.vjp`` differentiates it.

    Returns the premultiplied feature sums (a, f, p) and the transmittance left (a, p), so
    coverage is ``1 - T``; with ``top`` also each pixel's :func:`top_key` (the item of the
    largest weight; no gradient). Differentiable in ``items``, ``features`` and ``slopes``, and
    in the per-row pixel values named in ``pixel_grads`` (``alpha_fn`` is then differentiated by
    ``jax.vjp``); other ``pixels`` are constants.
    """
    return _composite(alpha_fn, top, tuple(pixel_grads), items, features, slopes, lists, pixels)


def _gather(items: dict, features, slopes, lists):
    """Each list slot's item fields (a, k), features (a, f, k) and slopes (a, s, k)."""
    idx = jnp.maximum(lists, 0)
    slots = jax.tree_util.tree_map(lambda x: x[idx], items)
    feats = jnp.swapaxes(features[idx], 1, 2)
    return slots, feats, None if slopes is None else jnp.swapaxes(slopes[idx], 1, 2)


def _split_pixels(pixels: dict) -> tuple[dict, dict]:
    """Per-row pixel values (a, p), and scalar constants."""
    rows = {k: v for k, v in pixels.items() if jnp.ndim(v) == 2}
    return rows, {k: v for k, v in pixels.items() if k not in rows}


def _in_front(alpha: Float[Array, "a k p"]) -> tuple[Float[Array, "a k p"], Float[Array, "a p"]]:
    """The transmittance in front of each slot (the exclusive product of 1 - alpha over the
    slots), and behind the last."""
    trans = [jnp.ones_like(alpha[:, 0])]
    for j in range(alpha.shape[1]):
        trans.append(trans[-1] * (1.0 - alpha[:, j]))
    return jnp.stack(trans[:-1], axis=1), trans[-1]


@partial(jax.custom_vjp, nondiff_argnums=(0, 1, 2))
def _composite(alpha_fn, top, pixel_grads, items, features, slopes, lists, pixels):
    slots, feats, slps = _gather(items, features, slopes, lists)
    interpolate = slopes is not None
    a, k = lists.shape
    shape = (a, k, pixels["x"].shape[1])

    # Every slot's footprint, one slot at a time into an (a, k, p) buffer: what a loop writes, XLA
    # keeps in memory, so each footprint is computed once (fused into the products below, it
    # would be computed again for each of them).
    def step(carry, xs):
        alphas, ts = carry
        item, ok, j = xs
        out = alpha_fn(item, pixels)
        alpha, t = out if interpolate else (out, None)
        alphas = jax.lax.dynamic_update_index_in_dim(alphas, jnp.where(ok[:, None], alpha, 0.0), j, axis=1)
        if interpolate:
            ts = jax.lax.dynamic_update_index_in_dim(ts, t, j, axis=1)
        return (alphas, ts), None

    dtype = features.dtype
    init = (jnp.zeros(shape, dtype), jnp.zeros(shape if interpolate else (), dtype))
    xs = (jax.tree_util.tree_map(lambda x: x.T, slots), (lists >= 0).T, jnp.arange(k))
    (alpha, t), _ = jax.lax.scan(step, init, xs)
    before, trans = _in_front(alpha)
    weight = before * alpha
    color = jnp.einsum("akp,afk->afp", weight, feats)
    if interpolate:
        s = slopes.shape[1]
        color = jnp.concatenate([color[:, :s] + jnp.einsum("akp,afk->afp", weight * t, slps), color[:, s:]], axis=1)
    out = (color, trans)
    if top:
        out += (jnp.max(top_key(jax.lax.stop_gradient(weight), lists[:, :, None]), axis=1),)
    return out


def _composite_fwd(alpha_fn, top, pixel_grads, items, features, slopes, lists, pixels):
    out = _composite(alpha_fn, top, pixel_grads, items, features, slopes, lists, pixels)
    return out, (items, features, slopes, lists, pixels)


def _by_blocks(fn, rows: tuple, consts: dict):
    """``fn(rows, consts)`` over blocks of :data:`BLOCK_ROWS` rows, one after another, ``rows`` a
    tuple of pytrees whose leaves lead with the row axis; the outputs are joined again."""
    a = jax.tree_util.tree_leaves(rows)[0].shape[0]
    b = min(BLOCK_ROWS, a)
    n = -(-a // b)

    def split(x):  # padding rows have empty lists (-1)
        x = jnp.pad(x, [(0, n * b - a)] + [(0, 0)] * (x.ndim - 1), constant_values=-1 if x.dtype == jnp.int32 else 0)
        return x.reshape((n, b) + x.shape[1:])

    out = jax.lax.map(lambda block: fn(block, consts), jax.tree_util.tree_map(split, rows))
    return jax.tree_util.tree_map(lambda x: x.reshape((n * b,) + x.shape[2:])[:a], out)


def _backward_block(alpha_fn, pixel_grads, block, consts):
    """One block's cotangents of its slots' items (a, k), features (a, k, f) and slopes, and of
    its pixel values named in ``pixel_grads`` (a, p)."""
    slots, feats, slps, lists, rows, g_color, g_trans = block
    interpolate = slps is not None
    # All of the block's slots at once: item fields (a, k), pixel values (a, 1, p).
    pixels = {**{name: v[:, None] for name, v in rows.items()}, **consts}
    if pixel_grads:
        fixed = {k: v for k, v in pixels.items() if k not in pixel_grads}
        vjp = lambda it, px: jax.vjp(lambda i, d: alpha_fn(i, {**fixed, **d}), it,  # noqa: E731
                                     {k: px[k] for k in pixel_grads})
    else:
        vjp = getattr(alpha_fn, "vjp", None) or (lambda it, px: jax.vjp(lambda i: alpha_fn(i, px), it))
    out = alpha_fn(slots, pixels)
    alpha, t = out if interpolate else (out, None)
    alpha = jnp.where((lists >= 0)[:, :, None], alpha, 0.0)
    before, _ = _in_front(alpha)
    weight = before * alpha
    # e_k: the output's cotangent dotted with slot k's features at each pixel.
    e = jnp.einsum("afp,afk->akp", g_color, feats)
    if interpolate:
        s = slps.shape[1]
        es = jnp.einsum("afp,afk->akp", g_color[:, :s], slps)
        e = e + t * es
    # behind_k: the cotangent-weighted colour composited behind slot k, starting with the
    # transmittance's own cotangent (the background). d out / d alpha_k = T_k (e_k - behind_k).
    behind = [g_trans]
    for j in reversed(range(alpha.shape[1])):
        behind.append(alpha[:, j] * e[:, j] + (1.0 - alpha[:, j]) * behind[-1])
    behind = jnp.stack(behind[-2::-1], axis=1)
    g_alpha = before * (e - behind)
    back = vjp(slots, pixels)[1]
    g_alpha = jnp.where((lists >= 0)[:, :, None], g_alpha, 0.0)  # empty slots' pixels get nothing
    g_slps = None
    if interpolate:
        g = back((g_alpha, weight * es))
        g_slps = jnp.einsum("akp,afp->akf", weight * t, g_color[:, :s])
    else:
        g = back(g_alpha)
    g_pixels = {k: v[:, 0] for k, v in g[1].items()} if pixel_grads else {}
    return g[0], jnp.einsum("akp,afp->akf", weight, g_color), g_slps, g_pixels


def _composite_bwd(alpha_fn, top, pixel_grads, res, cot):
    items, features, slopes, lists, pixels = res
    g_color, g_trans = cot[:2]
    slots, feats, slps = _gather(items, features, slopes, lists)
    rows, consts = _split_pixels(pixels)
    g_slots, g_feats, g_slps, g_rows = _by_blocks(partial(_backward_block, alpha_fn, pixel_grads),
                                          (slots, feats, slps, lists, rows, g_color, g_trans), consts)
    # One scatter of every slot's cotangents, item fields, features and slopes side by side:
    # XLA on the CPU scatters a row of values an index far faster than one value an index.
    names = sorted(g_slots)
    parts = [g_slots[k][..., None] for k in names] + [g_feats] + ([] if slopes is None else [g_slps])
    rows_g = jnp.concatenate(parts, axis=-1) * (lists >= 0)[..., None].astype(features.dtype)
    total = jnp.zeros((features.shape[0], rows_g.shape[-1]), features.dtype).at[jnp.maximum(lists, 0)].add(rows_g)
    g_items = {k: total[:, i].astype(items[k].dtype) for i, k in enumerate(names)}
    f = features.shape[1]
    g_features = total[:, len(names):len(names) + f]
    g_slopes = None if slopes is None else total[:, len(names) + f:]
    g_pixels = {k: g_rows[k] if k in g_rows else jnp.zeros_like(v) for k, v in pixels.items()}
    return g_items, g_features, g_slopes, None, g_pixels


_composite.defvjp(_composite_fwd, _composite_bwd)
