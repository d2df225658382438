"""What every export format shares: the output name's check and the hair's lit tones."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import DiffhairError
from ..model import ShadingParams
from ..spline import SAMPLES_PER_SEGMENT, dense_curve

#: The head's radius in metres in files with real units (an adult head is about 18 cm across):
#: diffhair's units are the head's radius, which has no size of its own.
HEAD_RADIUS_M = 0.09


def checked_out(out: str | Path, suffixes: tuple[str, ...]) -> Path:
    """``out`` as a Path, refused in one line where its suffix is not one of ``suffixes`` or
    its folder does not exist (before any work is done)."""
    out = Path(out)
    if out.suffix.lower() not in suffixes:
        raise DiffhairError(f"--out {out}: expected a {' or '.join(suffixes)} file name")
    if not (out.parent if str(out.parent) else Path(".")).is_dir():
        raise DiffhairError(f"--out {out}: folder {out.parent} does not exist")
    return out


def lit_tones(normals: np.ndarray, shading: ShadingParams) -> np.ndarray:
    """The toon ramp's colour (RGB) at each normal under the style's light, as the GL renderer's
    ramp texture gives it."""
    from ..gl.textures import ramp_rows

    tone = ramp_rows(np.asarray(shading.hair_thresholds), np.asarray(shading.hair_colors))
    ndotl = np.asarray(normals, np.float64) @ np.asarray(shading.light_direction, np.float64)
    return tone[np.clip(((ndotl + 1.0) * 0.5 * len(tone)).astype(int), 0, len(tone) - 1)]


def point_fractions(points: np.ndarray, counts: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The arc-length fraction of every control point along its strand's spline (s, c), with the
    dense curve and its cumulative length (for positions at other fractions)."""
    curve, cum = dense_curve(np.asarray(points, np.float64), np.asarray(counts), xp=np)
    at_point = cum[:, ::SAMPLES_PER_SEGMENT][:, : points.shape[1]]  # the start of segment i is point i
    return at_point / np.maximum(cum[:, -1:], 1e-12), curve, cum


def lit_and_shade(thresholds, colors) -> tuple[np.ndarray, np.ndarray, float]:
    """The two tones a two-tone toon shader (MToon) keeps of a ramp: the lit colour (the top
    tone), the shade colour (the tone under it) and the N.L where one gives way to the other."""
    colors = np.asarray(colors, np.float64)
    return colors[-1], colors[-2], float(np.asarray(thresholds)[-1])


def srgb_to_linear(c) -> np.ndarray:
    """Style colours are sRGB (as drawn); glTF's colour factors and COLOR_0 are linear."""
    c = np.asarray(c, np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
