"""The toon-ramp texture of the GL pipeline, made by code (paper 3.4.1). (The zigzag highlight
of 3.4.2 is computed in strips.frag with the JAX renderer's formula, for strips of any length.)"""

from __future__ import annotations

import numpy as np

#: Texels of a ramp over N.L in [-1, 1] (nearest sampling: 0.002 in N.L per texel).
RAMP_TEXELS = 1024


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
