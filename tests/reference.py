"""The slow, obviously-correct reference of the splat compositor (SPEC 2).

For every pixel it walks all splats in drawing order (back to front) and paints each over what
is there: ``C = (1 - a) C + a f``. It imports nothing from the renderer: the segment splat's
footprint (the round-capped segment from a particle to the next, its radius running linearly
along it), the feature interpolation along the segment and the body test are written again here
from their definitions.
"""

import jax
import jax.numpy as jnp


def _step01(x):
    x = jnp.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def reference_composite(x, y, dx, dy, r, dr, z, opacity, features, slopes, order, width, height, body_depth,
                        body_cov, aa, zsoft, extrapolate):
    """Per-pixel painter's loop. Splat i covers the pixels within r_i + u dr_i of the point
    a_i + u d_i nearest them (u in [0, 1]); the first features take the value
    ``features + clip(t, -extrapolate, 1 + extrapolate) * slopes`` at a pixel of axis
    coordinate t. Returns (features (h, w, f) premultiplied, coverage (h, w))."""
    py, px = jnp.meshgrid(jnp.arange(height) + 0.5, jnp.arange(width) + 0.5, indexing="ij")
    k = slopes.shape[1]

    def paint(carry, i):
        color, cover = carry
        ox, oy = px - x[i], py - y[i]
        length2 = dx[i] ** 2 + dy[i] ** 2
        t = jnp.where(length2 > 1e-4, (ox * dx[i] + oy * dy[i]) / jnp.maximum(length2, 1e-4), 0.0)
        u = jnp.clip(t, 0.0, 1.0)
        dist2 = (ox - u * dx[i]) ** 2 + (oy - u * dy[i]) ** 2
        radius = r[i] + u * dr[i]
        mean_radius = r[i] + 0.5 * dr[i]
        cover_i = _step01((radius ** 2 - dist2) / (2.0 * mean_radius * aa) + 0.5)
        hidden = body_cov * _step01((z[i] - body_depth) / zsoft + 0.5)
        a = opacity * cover_i * (1.0 - hidden)
        tf = jnp.clip(t, -extrapolate, 1.0 + extrapolate)
        rest = jnp.broadcast_to(features[i, k:], tf.shape + (features.shape[1] - k,))
        f = jnp.concatenate([features[i, :k] + tf[..., None] * slopes[i], rest], axis=-1)
        color = (1.0 - a)[..., None] * color + a[..., None] * f
        cover = (1.0 - a) * cover + a
        return (color, cover), None

    init = (jnp.zeros((height, width, features.shape[1]), features.dtype), jnp.zeros((height, width), features.dtype))
    (color, cover), _ = jax.lax.scan(paint, init, order)
    return color, cover


def reference_identities(points, widths, left, right):
    """The strand colouring compared strand pair by strand pair (what diffhair.model's k-d tree
    version must equal)."""
    import numpy as np

    from diffhair.model import simplex_vertices

    s = len(points)
    verts = simplex_vertices()
    closeness = np.zeros((s, s))
    for i in range(s):
        for j in range(i + 1, s):
            d = np.linalg.norm(points[i][:, None] - points[j][None], axis=-1).min()
            reach = widths[i] + widths[j]
            closeness[i, j] = closeness[j, i] = max(0.0, 1.0 - d / (2.0 * reach))
    for i in range(s):
        for j in (left[i], right[i]):
            if j >= 0:
                closeness[i, j] = closeness[j, i] = max(closeness[i, j], 1.0)
    colour = np.full(s, -1)
    for i in np.argsort(-closeness.sum(1), kind="stable"):
        cost = np.zeros(len(verts))
        for j in np.nonzero(closeness[i] > 0)[0]:
            if colour[j] >= 0:
                cost[colour[j]] += closeness[i, j]
        cost += 1e-3 * np.arange(len(verts))
        colour[i] = int(np.argmin(cost))
    return verts[colour]
