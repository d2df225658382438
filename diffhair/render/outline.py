"""Silhouettes from the reference buffer (paper 3.3): a Sobel filter on the soft buffer.

Images here are channels first, (c, h, w): XLA on the CPU vectorises whole planes far better
than a minor axis of a few channels.
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Float

from .shade import smoothstep01

_SMOOTH = (1.0, 2.0, 1.0)
_DIFF = (-1.0, 0.0, 1.0)


def _correlate(img, kx, ky):
    """Separable 3x3 correlation with edge replication; img is (c, h, w)."""
    p = jnp.pad(img, ((0, 0), (1, 1), (1, 1)), mode="edge")
    h, w = img.shape[1:]
    rows = sum(k * p[:, :, i:i + w] for i, k in enumerate(kx) if k)
    return sum(k * rows[:, j:j + h] for j, k in enumerate(ky) if k)


def sobel(img: Float[Array, "c h w"]) -> tuple[Float[Array, "c h w"], Float[Array, "c h w"]]:
    """Horizontal and vertical Sobel responses, per channel, scaled so a unit step gives 1."""
    return _correlate(img, _DIFF, _SMOOTH) / 4.0, _correlate(img, _SMOOTH, _DIFF) / 4.0


def edge_strength(img: Float[Array, "c h w"]) -> Float[Array, "h w"]:
    """Sobel gradient magnitude over all channels (a vector-valued edge detector)."""
    gx, gy = sobel(img)
    sq = sum(gx[c] * gx[c] + gy[c] * gy[c] for c in range(img.shape[0]))
    return jnp.sqrt(sq + 1e-12) - 1e-6


def sobel_outline(reference: Float[Array, "c h w"], threshold, softness) -> Float[Array, "h w"]:
    """Ink in [0, 1] where the reference buffer's edge strength passes ``threshold``."""
    return smoothstep01((edge_strength(reference) - threshold) / softness + 0.5)
