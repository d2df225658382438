"""What a fit changes: offsets of the control points from the initial style, log-widths, and the
shading parameters the drawing determines. :func:`assemble` turns them into the renderer's
:class:`HairParams` and :class:`ShadingParams`, with the roots kept on the scalp."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from diffhair.model import HairLayout, HairParams, ShadingParams, safe_normalize


class FitParams(eqx.Module):
    offset: Float[Array, "s c 3"]  # control points minus the initial ones
    log_width: Float[Array, "s"]
    light: Float[Array, "3"]  # light direction, normalised when assembled
    hair_thresholds: Float[Array, "k"]
    hair_colors: Float[Array, "k+1 3"]
    weight: Float[Array, ""]
    log_shininess: Float[Array, ""]
    spec_threshold: Float[Array, ""]

    @staticmethod
    def start(hair: HairParams, shading: ShadingParams) -> "FitParams":
        return FitParams(
            offset=jnp.zeros_like(hair.points), log_width=jnp.log(hair.widths),
            light=shading.light_direction, hair_thresholds=shading.hair_thresholds,
            hair_colors=shading.hair_colors, weight=shading.weight,
            log_shininess=jnp.log(shading.shininess), spec_threshold=shading.spec_threshold)


#: Which leaves each optimiser group holds (learning rates differ per group).
SHAPE = ("offset", "log_width")
SHADE = ("light", "hair_thresholds", "hair_colors", "weight", "log_shininess", "spec_threshold")


#: Smallest gap between consecutive tone thresholds (a style file needs them strictly increasing).
THRESHOLD_GAP = 1e-3


def increasing(thresholds):
    """Sorted thresholds, each at least :data:`THRESHOLD_GAP` above the one before."""
    t = jnp.sort(thresholds)
    k = jnp.arange(t.shape[0], dtype=t.dtype) * THRESHOLD_GAP
    return jax.lax.cummax(t - k) + k


def assemble(p: FitParams, layout: HairLayout, hair0: HairParams, shading0: ShadingParams
             ) -> tuple[HairParams, ShadingParams]:
    """Renderer parameters for the fitted values: roots projected onto the head sphere (the
    scalp), widths and colours kept in range, the light a unit vector."""
    center = jnp.asarray(layout.head_center, hair0.points.dtype)
    radius = jnp.asarray(layout.head_radius, hair0.points.dtype)
    points = hair0.points + p.offset
    up = jnp.broadcast_to(jnp.array([0.0, 1.0, 0.0], points.dtype), points[:, 0].shape)
    root = center + radius * safe_normalize(points[:, 0] - center, up)
    points = points.at[:, 0].set(root)
    hair = HairParams(points, jnp.exp(p.log_width))
    shading = eqx.tree_at(
        lambda s: (s.light_direction, s.hair_thresholds, s.hair_colors, s.weight, s.shininess, s.spec_threshold),
        shading0,
        (safe_normalize(p.light, shading0.light_direction), increasing(p.hair_thresholds),
         jnp.clip(p.hair_colors, 0.0, 1.0), jnp.clip(p.weight, 0.0, 1.0), jnp.exp(p.log_shininess),
         p.spec_threshold))
    return hair, shading
