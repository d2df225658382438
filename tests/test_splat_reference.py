"""The tiled compositor of segment splats against the per-pixel reference, forward and by a
random-cotangent VJP, on a real template at 64 x 64 with tiles filled to capacity."""

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from diffhair import head_camera
from diffhair.model import particles_jit, segment_ends
from diffhair.render import Renderer, Sharpness
from diffhair.constants import EXTRAPOLATE
from diffhair.render.splat import Body, capsule_alpha, project_segments
from diffhair.render.tiles import TileGrid, bin_to_tiles, join_chunks, splat

from .reference import reference_composite

SIZE = 64


@pytest.fixture(scope="module")
def scene(long_model):
    style, layout, hair, shading = long_model
    camera = head_camera(SIZE, SIZE)
    sharp = Sharpness.soft()
    renderer = Renderer(layout, SIZE, SIZE)
    order = renderer.order(hair, camera)
    parts = particles_jit(layout, hair)
    items, lo, hi = jax.jit(project_segments)(parts, segment_ends(layout), camera, sharp.aa_px)
    body_cov, body_depth, _ = jax.jit(Body.maps)(camera, layout.head_center, layout.head_radius, sharp.aa_px)
    rng = np.random.default_rng(0)
    feats = jnp.asarray(rng.uniform(size=(layout.n_particles, 3)), jnp.float32)
    slopes = jnp.asarray(rng.normal(scale=0.2, size=(layout.n_particles, 1)), jnp.float32)
    return dict(layout=layout, camera=camera, sharp=sharp, order=order, items=items, lo=lo, hi=hi,
                body_cov=body_cov, body_depth=body_depth, feats=feats, slopes=slopes)


# The pieces under test, each compiled as one program (run op by op, every operation compiled
# alone: minutes where these take seconds).
_bin = jax.jit(bin_to_tiles, static_argnames=("grid", "chunk", "max_rows", "max_tiles", "max_chunks", "span"))


@functools.partial(jax.jit, static_argnames=("grid", "grad_maps"))
def _splat(items, feats, slopes, bins, body_depth, body_cov, sharp, grid, grad_maps=()):
    return splat(capsule_alpha, items, feats, bins, grid, {"zbody": body_depth, "body": body_cov},
                 {"aa": sharp.aa_px, "zsoft": sharp.occlusion, "opacity": sharp.opacity}, slopes=slopes,
                 grad_maps=grad_maps)


@jax.jit
def _reference(items, feats, slopes, order, body_depth, body_cov, sharp):
    return reference_composite(*(items[k] for k in ("x", "y", "dx", "dy", "r", "dr", "z")), sharp.opacity, feats,
                               slopes, order, SIZE, SIZE, body_depth, body_cov, sharp.aa_px, sharp.occlusion,
                               EXTRAPOLATE)


def _exact_bins(s, chunk):
    """Bins sized exactly to this view: the fullest tile uses every chunk, every row is used."""
    grid = TileGrid(SIZE, SIZE)
    ftb = jnp.asarray(s["order"][::-1], jnp.int32)
    roomy = _bin(s["lo"], s["hi"], ftb, grid, chunk=chunk, max_rows=1, max_tiles=grid.n_tiles, max_chunks=64,
                 span=12)
    max_chunks = -(-int(roomy.max_count) // chunk)
    bins = _bin(s["lo"], s["hi"], ftb, grid, chunk=chunk, max_rows=int(roomy.rows_used),
                max_tiles=int(roomy.active), max_chunks=max_chunks, span=12)
    assert int(bins.dropped_items) == 0 and int(bins.dropped_tiles) == 0 and int(bins.clipped_items) == 0
    full_rows = jnp.sum(bins.row_items >= 0, axis=1)
    assert int(jnp.max(jnp.sum(bins.tile_rows >= 0, axis=1))) == max_chunks  # fullest tile at capacity
    assert bool(jnp.all(bins.row_tile >= 0))  # every row in use
    return grid, bins, full_rows


def _fast(s, grid, bins, items, feats, slopes, grad_maps=()):
    images, trans, _ = _splat(items, feats, slopes, bins, s["body_depth"], s["body_cov"], s["sharp"], grid=grid,
                              grad_maps=grad_maps)
    return images, trans


def _slow(s, items, feats, slopes):
    color, cover = _reference(items, feats, slopes, jnp.asarray(s["order"]), s["body_depth"], s["body_cov"],
                              s["sharp"])
    return jnp.moveaxis(color, -1, 0), 1.0 - cover


@pytest.mark.parametrize("chunk", [8, 256])
def test_forward_matches_reference(scene, chunk):
    grid, bins, _ = _exact_bins(scene, chunk)
    fast_c, fast_t = _fast(scene, grid, bins, scene["items"], scene["feats"], scene["slopes"])
    slow_c, slow_t = _slow(scene, scene["items"], scene["feats"], scene["slopes"])
    assert float(jnp.mean(1 - slow_t)) > 0.2  # the template really covers the image
    np.testing.assert_allclose(np.asarray(fast_t), np.asarray(slow_t), atol=2e-5)
    np.testing.assert_allclose(np.asarray(fast_c), np.asarray(slow_c), atol=2e-5)


def test_vjp_matches_reference(scene):
    grid, bins, _ = _exact_bins(scene, 8)
    rng = np.random.default_rng(1)
    cot_c = jnp.asarray(rng.normal(size=(3, SIZE, SIZE)), jnp.float32)
    cot_t = jnp.asarray(rng.normal(size=(SIZE, SIZE)), jnp.float32)

    def grads(fn):
        (c, t), pull = jax.vjp(lambda it, f, sl: fn(it, f, sl), scene["items"], scene["feats"], scene["slopes"])
        return pull((cot_c, cot_t))

    fast = grads(lambda it, f, sl: _fast(scene, grid, bins, it, f, sl))
    slow = grads(lambda it, f, sl: _slow(scene, it, f, sl))
    for key in ("x", "y", "dx", "dy", "r", "dr", "z"):
        a, b = np.asarray(fast[0][key]), np.asarray(slow[0][key])
        assert np.abs(b).max() > 1e-4, key  # the reference really depends on it
        np.testing.assert_allclose(a, b, atol=2e-3 * np.abs(b).max() + 1e-5, err_msg=key)
    for i in (1, 2):  # features, slopes
        np.testing.assert_allclose(np.asarray(fast[i]), np.asarray(slow[i]), atol=1e-3 * np.abs(np.asarray(slow[i])).max())


def test_vjp_reaches_the_pixel_maps_asked_for(scene):
    """A per-pixel map named in ``grad_maps`` (the strips read the hair's depth so) gets its
    cotangent; the others stay constants."""
    grid, bins, _ = _exact_bins(scene, 8)
    cot_c = jnp.asarray(np.random.default_rng(3).normal(size=(3, SIZE, SIZE)), jnp.float32)

    def fast(zbody):
        images, trans = _fast(dict(scene, body_depth=zbody), grid, bins, scene["items"], scene["feats"],
                              scene["slopes"], grad_maps=("zbody",))
        return jnp.sum(images * cot_c) + jnp.sum(trans)

    def slow(zbody):
        c, t = _slow(dict(scene, body_depth=zbody), scene["items"], scene["feats"], scene["slopes"])
        return jnp.sum(c * cot_c) + jnp.sum(t)

    want = np.asarray(jax.jit(jax.grad(slow))(scene["body_depth"]))
    assert np.abs(want).max() > 1e-3  # the head does hide hair here
    np.testing.assert_allclose(np.asarray(jax.jit(jax.grad(fast))(scene["body_depth"])), want, atol=2e-3 * np.abs(want).max())


def test_hand_written_pullback_matches_autodiff(scene):
    rng = np.random.default_rng(2)
    m, p = 40, 64
    pix = {"x": jnp.asarray(rng.uniform(20, 44, (m, p)), jnp.float32),
           "y": jnp.asarray(rng.uniform(20, 44, (m, p)), jnp.float32),
           "zbody": jnp.asarray(rng.uniform(7, 9, (m, p)), jnp.float32),
           "body": jnp.asarray(rng.uniform(0, 1, (m, p)), jnp.float32),
           "aa": jnp.float32(2.0), "zsoft": jnp.float32(0.5), "opacity": jnp.float32(0.9)}
    item = {k: v[:m] for k, v in scene["items"].items()}
    item["x"] = jnp.asarray(rng.uniform(24, 40, m), jnp.float32)
    item["y"] = jnp.asarray(rng.uniform(24, 40, m), jnp.float32)
    item["dx"] = jnp.asarray(rng.uniform(-6, 6, m), jnp.float32)
    item["dy"] = jnp.asarray(rng.uniform(-6, 6, m), jnp.float32)
    item["z"] = jnp.asarray(rng.uniform(7.5, 8.5, m), jnp.float32)
    cot = (jnp.asarray(rng.normal(size=(m, p)), jnp.float32), jnp.asarray(rng.normal(size=(m, p)), jnp.float32))
    want, pull = jax.vjp(lambda it: capsule_alpha(it, pix), item)
    got, back = capsule_alpha.vjp(item, pix)
    for a, b in zip(got, want):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), atol=1e-6)
    for k, v in pull(cot)[0].items():
        np.testing.assert_allclose(np.asarray(back(cot)[0][k]), np.asarray(v), rtol=1e-4, atol=1e-4, err_msg=k)


def test_overflow_is_counted_and_warned(long_model):
    style, layout, hair, shading = long_model
    camera = head_camera(SIZE, SIZE)
    renderer = Renderer(layout, SIZE, SIZE)
    renderer(hair, shading, camera)  # plans sizes
    tight = dataclasses.replace(renderer.config, max_chunks=1, chunk=8)
    small = Renderer(layout, SIZE, SIZE, config=tight)
    with pytest.warns(RuntimeWarning, match="contributions dropped"):
        layers = small(hair, shading, camera)
    assert int(layers.stats["dropped_splats"]) > 0


def _join_reference(color, trans, tile_rows, g_c, g_t):
    """The tile join as a loop over chunks in float32, each product rounded before it is added:
    the arithmetic of the join before it was a scan, which fits were measured with."""
    f32 = np.float32
    a, j = tile_rows.shape
    acc_c, acc_t = np.zeros((a,) + color.shape[1:], f32), np.ones((a,) + trans.shape[1:], f32)
    prefix = np.ones((a, j) + trans.shape[1:], f32)
    chunk = []
    for k in range(j):
        r, has = np.maximum(tile_rows[:, k], 0), tile_rows[:, k] >= 0
        c, t = np.where(has[:, None, None], color[r], f32(0)), np.where(has[:, None], trans[r], f32(1))
        chunk.append((c, t))
        prefix[:, k] = acc_t
        acc_c = acc_c + acc_t[:, None] * c
        acc_t = acc_t * t
    behind, suffix = np.zeros_like(g_c), np.ones_like(g_t)
    d_trans = np.zeros_like(prefix)
    for k in reversed(range(j)):
        c, t = chunk[k]
        s = np.zeros_like(g_t)
        for i in range(g_c.shape[1]):
            s = s + g_c[:, i] * behind[:, i]
        d_trans[:, k] = prefix[:, k] * (s + g_t * suffix)
        behind = c + t[:, None] * behind
        suffix = t * suffix
    return acc_c, acc_t, d_trans


@pytest.mark.parametrize("chunks", [1, 7, 30])
def test_tile_join_matches_the_products_then_sums_loop(chunks):
    """join_chunks runs as a scan; XLA would fuse a step's ``acc + T c`` into a multiply-add
    that rounds once. Its colour and transmittance must be the reference loop's to the last bit
    (the arithmetic of the unrolled loop it replaced), and the transmittance's cotangent the
    reference's to float32 rounding (XLA may fuse the backward's sums into multiply-adds)."""
    rng = np.random.default_rng(chunks)
    a, f, p = 24, 5, 64
    m = a * chunks
    color = rng.random((m, f, p), np.float32)
    trans = rng.random((m, p), np.float32)
    tile_rows = np.where(rng.random((a, chunks)) < 0.8, rng.permutation(m).reshape(a, chunks), -1).astype(np.int32)
    row_slot = np.full(m, -1, np.int32)
    for t, k in zip(*np.nonzero(tile_rows >= 0)):
        row_slot[tile_rows[t, k]] = t * chunks + k
    g_c, g_t = rng.normal(size=(a, f, p)).astype(np.float32), rng.normal(size=(a, p)).astype(np.float32)

    def joined(c, t):
        return join_chunks(c, t, jnp.asarray(tile_rows), jnp.asarray(row_slot))

    @jax.jit
    def run(c, t, gc, gt):
        out, back = jax.vjp(joined, c, t)
        return out, back((gc, gt))

    (acc_c, acc_t), (_, d_trans) = run(color, trans, g_c, g_t)
    want_c, want_t, want_d = _join_reference(color, trans, tile_rows, g_c, g_t)
    np.testing.assert_array_equal(np.asarray(acc_c), want_c)
    np.testing.assert_array_equal(np.asarray(acc_t), want_t)
    live = row_slot >= 0
    slot = np.maximum(row_slot, 0)
    np.testing.assert_allclose(np.asarray(d_trans)[live], want_d.reshape(a * chunks, p)[slot][live], rtol=1e-5, atol=1e-6)
