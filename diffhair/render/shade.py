"""Toon shading (paper 3.4): the ramp for diffuse tones and the specular term of 3.4.2."""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Float

from ..model import safe_normalize


def smoothstep01(x):
    """3x^2 - 2x^3 on [0, 1], clamped outside: a C1 step from 0 to 1."""
    x = jnp.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def toon_ramp(ndotl: Float[Array, "*s"], thresholds: Float[Array, "k"], colors: Float[Array, "k+1 3"],
              softness) -> Float[Array, "*s 3"]:
    """Flat tones: colour i where thresholds[i-1] <= N.L < thresholds[i], each boundary a
    smooth step ``softness`` wide in N.L (hard when it is small).

    Applied per pixel to the composited N.L (deferred shading), which is the fix for the paper's
    figure-10 artefact: stepping each billboard and then painting them gives particle-shaped
    bands, stepping the blended N.L gives clean tone regions.
    """
    out = jnp.broadcast_to(colors[0], ndotl.shape + (3,))
    for i in range(thresholds.shape[0]):  # a few tones: unrolled, no reduction over a tiny axis
        step = smoothstep01((ndotl - thresholds[i]) / softness + 0.5)
        out = out + step[..., None] * (colors[i + 1] - colors[i])
    return out


def specular_term(normal, tangent, light_dir, *, ks, weight, shininess) -> Float[Array, "n"]:
    """K_s max(L.W, 0)^shininess with W = normalize(N w + normalize(T) (1 - w)) (SPEC 1): the
    tangent is unit, so particle spacing does not move the highlight. The light colour is
    applied where the strips are drawn."""
    w = safe_normalize(normal * weight + tangent * (1.0 - weight), normal)
    ldotw = jnp.sum(w * light_dir, axis=-1)
    base = jnp.maximum(ldotw, 1e-6)
    return ks * jnp.where(ldotw > 1e-6, jnp.power(base, shininess), 0.0)


def soft_membership(spec, threshold, softness):
    """Smooth 'passes the threshold' in [0, 1]: a C1 step ``softness`` wide centred on the
    threshold, exactly 0 below it and 1 above, so threshold, weight and shininess get gradients
    and a sample's membership starts and ends with slope 0."""
    return smoothstep01((spec - threshold) / softness + 0.5)
