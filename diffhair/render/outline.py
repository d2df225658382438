"""Silhouettes from the reference buffer (paper 3.3): a Sobel filter on the soft buffer, and
every strand boundary inked.

The soft buffer composites each strand's identity vector (one of five, coloured so that strands
that touch in 3D differ), which carries gradients to the edges' positions but cannot tell two
strands of one colour apart where they meet on screen. So the topmost strand at each pixel is
kept too, and where the Sobel filter's taps fall on two strands of one colour, their term is
corrected to what two colours give (:func:`strand_edges`): every pair of strands that meet is
inked alike, in every view. The correction is weighted by the soft coverage, so the outline
stays differentiable (its masks, which strand is on top, are discrete, like the draw order).

Images here are channels first, (c, h, w): XLA on the CPU vectorises whole planes far better
than a minor axis of a few channels.
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Float, Int

from ..constants import ID_CROSS, ID_STEP
from .shade import smoothstep01

_SMOOTH = (1.0, 2.0, 1.0)
_DIFF = (-1.0, 0.0, 1.0)
#: The Sobel taps with non-zero weight, (row offset, column offset, weight), per direction.
_TAPS_X = tuple((j - 1, i - 1, _DIFF[i] * _SMOOTH[j]) for j in range(3) for i in range(3) if _DIFF[i])
_TAPS_Y = tuple((j - 1, i - 1, _SMOOTH[i] * _DIFF[j]) for j in range(3) for i in range(3) if _DIFF[j])


def _correlate(img, kx, ky):
    """Separable 3x3 correlation with edge replication; img is (c, h, w)."""
    p = jnp.pad(img, ((0, 0), (1, 1), (1, 1)), mode="edge")
    h, w = img.shape[1:]
    rows = sum(k * p[:, :, i:i + w] for i, k in enumerate(kx) if k)
    return sum(k * rows[:, j:j + h] for j, k in enumerate(ky) if k)


def sobel(img: Float[Array, "c h w"]) -> tuple[Float[Array, "c h w"], Float[Array, "c h w"]]:
    """Horizontal and vertical Sobel responses, per channel, scaled so a unit step gives 1."""
    return _correlate(img, _DIFF, _SMOOTH) / 4.0, _correlate(img, _SMOOTH, _DIFF) / 4.0


def squared_strength(img: Float[Array, "c h w"]) -> Float[Array, "h w"]:
    """Squared Sobel gradient magnitude summed over channels."""
    gx, gy = sobel(img)
    return sum(gx[c] * gx[c] + gy[c] * gy[c] for c in range(img.shape[0]))


def edge_strength(img: Float[Array, "c h w"]) -> Float[Array, "h w"]:
    """Sobel gradient magnitude over all channels (a vector-valued edge detector)."""
    return jnp.sqrt(squared_strength(img) + 1e-12) - 1e-6


def strand_edges(strand: Int[Array, "h w"], colour: Int[Array, "h w"], weight: Float[Array, "h w"]) -> Float[Array, "h w"]:
    """What the Sobel response of the identities misses where two strands of one colour meet:
    pixel p holds ``weight[p]`` times the identity of ``strand[p]`` (its colour ``colour[p]``;
    nothing where the strand is -1). With c_k the weighted taps of a kernel, the identities'
    squared response is the sum over tap pairs of c_k c_j (v_k . v_j); for two taps of one colour
    but different strands the buffer holds v_k . v_j = 1 where distinct strands should give
    ID_CROSS, and this returns the difference (edge replication, as :func:`sobel`)."""
    s = jnp.pad(strand, 1, mode="edge")
    c = jnp.pad(colour, 1, mode="edge")
    w = jnp.pad(weight / ID_STEP, 1, mode="edge")
    h, wd = strand.shape
    at = lambda a, dy, dx: a[1 + dy:1 + dy + h, 1 + dx:1 + dx + wd]  # noqa: E731
    total = jnp.zeros(strand.shape, weight.dtype)
    for taps in (_TAPS_X, _TAPS_Y):
        sk = [at(s, dy, dx) for dy, dx, _ in taps]
        ck = [at(c, dy, dx) for dy, dx, _ in taps]
        wk = [k * jnp.where(at(s, dy, dx) >= 0, at(w, dy, dx), 0.0) for dy, dx, k in taps]
        for i in range(len(taps)):
            for j in range(i + 1, len(taps)):
                missed = (ck[i] == ck[j]) & (sk[i] != sk[j])
                total = total + jnp.where(missed, 2.0 * (ID_CROSS - 1.0) * wk[i] * wk[j], 0.0)
    return total / 16.0


def sobel_outline(reference: Float[Array, "c h w"], threshold, softness,
                  strand: Int[Array, "h w"] | None = None, colour: Int[Array, "h w"] | None = None,
                  fade: Float[Array, "h w"] | None = None) -> Float[Array, "h w"]:
    """Ink in [0, 1] where the reference buffer's edge strength passes ``threshold``; with the
    topmost ``strand`` at each pixel, its identity's ``colour`` and ``fade`` (root fade times
    coverage), the strength counts strands of one colour as different (:func:`strand_edges`)."""
    sq = squared_strength(reference)
    if strand is not None:
        sq = sq + strand_edges(strand, colour, fade)
    strength = jnp.sqrt(jnp.maximum(sq, 0.0) + 1e-12) - 1e-6  # rounding can take a sum under 0
    return smoothstep01((strength - threshold) / softness + 0.5)
