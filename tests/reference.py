"""The slow, obviously-correct reference of the splat compositor (SPEC 2).

For every pixel it walks all splats in drawing order (back to front) and paints each over what
is there: ``C = (1 - a) C + a f``. It imports nothing from the renderer: the disc footprint and
the body test are written again here from their definitions.
"""

import jax
import jax.numpy as jnp


def _step01(x):
    x = jnp.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def reference_composite(x, y, r, z, o, features, order, width, height, body_depth, body_cov, aa, zsoft):
    """Per-pixel painter's loop. Returns (features (h, w, f) premultiplied, coverage (h, w))."""
    py, px = jnp.meshgrid(jnp.arange(height) + 0.5, jnp.arange(width) + 0.5, indexing="ij")

    def paint(carry, i):
        color, cover = carry
        d2 = (px - x[i]) ** 2 + (py - y[i]) ** 2
        disc = _step01((r[i] ** 2 - d2) / (2.0 * r[i] * aa) + 0.5)
        hidden = body_cov * _step01((z[i] - body_depth) / zsoft + 0.5)
        a = o[i] * disc * (1.0 - hidden)
        color = (1.0 - a)[..., None] * color + a[..., None] * features[i]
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
