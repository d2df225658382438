"""The textures of the GL pipeline, made by code: the toon ramps and the zigzag highlight
texture array (paper 3.4.1 and 3.4.2)."""

from __future__ import annotations

import numpy as np

from ..render.highlight import TEETH_PER_LINK

#: Texels of a ramp over N.L in [-1, 1] (nearest sampling: 0.002 in N.L per texel).
RAMP_TEXELS = 1024
#: Zigzag layers: layer k is a strip of k + 1 links; longer strips use the last one.
ZIGZAG_LAYERS = 16
ZIGZAG_SIZE = (1024, 64)  # texels along the whole strip, across


def ramp_rows(thresholds: np.ndarray, colors: np.ndarray) -> np.ndarray:
    """One ramp row (RAMP_TEXELS, 3): colour i where thresholds[i-1] <= N.L < thresholds[i]."""
    ndotl = (np.arange(RAMP_TEXELS) + 0.5) / RAMP_TEXELS * 2.0 - 1.0
    tone = np.searchsorted(np.asarray(thresholds, dtype=np.float64), ndotl, side="right")
    return np.asarray(colors, dtype=np.float32)[tone]


def ramp_texture_data(shading) -> np.ndarray:
    """(2, RAMP_TEXELS, 4) float32: hair tones on row 0, skin tones on row 1."""
    rows = [ramp_rows(np.asarray(shading.hair_thresholds), np.asarray(shading.hair_colors)),
            ramp_rows(np.asarray(shading.skin_thresholds), np.asarray(shading.skin_colors))]
    rgba = np.ones((2, RAMP_TEXELS, 4), np.float32)
    rgba[..., :3] = np.stack(rows)
    return rgba


def zigzag_texture_data(zig: float, layers: int = ZIGZAG_LAYERS, size=ZIGZAG_SIZE) -> np.ndarray:
    """(layers, h, w) uint8: the band of the JAX renderer's ``zigzag_alpha`` in strip
    coordinates. x is the position s along the whole strip; y maps v / hw in [-1, 1 + zig]
    (root side to the tips of the teeth); layer k has the 2 (k + 1) teeth of k + 1 links and the
    taper to points at both ends, so no strip is stretched or squashed."""
    w, h = size
    s = (np.arange(w) + 0.5) / w
    y = (np.arange(h) + 0.5) / h * (2.0 + zig) - 1.0
    taper = np.sqrt(np.clip(4.0 * s * (1.0 - s), 0.0, 1.0) + 1e-6)
    texel = (2.0 + zig) / h  # one texel across, in half widths: the edge's anti-aliasing
    out = np.empty((layers, h, w), np.uint8)
    for k in range(layers):
        phase = s * (k + 1) * TEETH_PER_LINK
        tooth = 1.0 - np.abs(2.0 * (phase - np.floor(phase)) - 1.0)
        lo = np.clip((y[:, None] + taper[None]) / texel + 0.5, 0.0, 1.0)
        hi = np.clip((taper * (1.0 + zig * tooth))[None] / texel - y[:, None] / texel + 0.5, 0.0, 1.0)
        out[k] = np.rint(255.0 * lo * hi).astype(np.uint8)
    return out
