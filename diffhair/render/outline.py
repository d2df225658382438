"""Silhouettes from the reference buffer (paper 3.3): a Sobel filter on the soft buffer."""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Float

from .shade import smoothstep01

_SMOOTH = jnp.array([1.0, 2.0, 1.0])
_DIFF = jnp.array([-1.0, 0.0, 1.0])


def _filter_rows_cols(img, kx, ky):
    """Separable 3x3 correlation with edge replication; img is (h, w, c)."""
    p = jnp.pad(img, ((1, 1), (1, 1), (0, 0)), mode="edge")
    h, w = img.shape[:2]
    rows = sum(kx[i] * p[:, i:i + w] for i in range(3))
    return sum(ky[j] * rows[j:j + h] for j in range(3))


def sobel(img: Float[Array, "h w c"]) -> tuple[Float[Array, "h w c"], Float[Array, "h w c"]]:
    """Horizontal and vertical Sobel responses, per channel, scaled so a unit step gives 1."""
    gx = _filter_rows_cols(img, _DIFF, _SMOOTH) / 4.0
    gy = _filter_rows_cols(img, _SMOOTH, _DIFF) / 4.0
    return gx, gy


def edge_strength(img: Float[Array, "h w c"]) -> Float[Array, "h w"]:
    """Sobel gradient magnitude over all channels (a vector-valued edge detector)."""
    gx, gy = sobel(img)
    sq = jnp.sum(gx * gx + gy * gy, axis=-1)
    return jnp.sqrt(sq + 1e-12) - 1e-6


def sobel_outline(reference: Float[Array, "h w c"], threshold, softness) -> Float[Array, "h w"]:
    """Ink in [0, 1] where the reference buffer's edge strength passes ``threshold``."""
    return smoothstep01((edge_strength(reference) - threshold) / softness + 0.5)
