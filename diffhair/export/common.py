"""What every export format shares: the output name's check and the hair's lit tones."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import DiffhairError
from ..model import ShadingParams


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
