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
