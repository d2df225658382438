"""Exporting a style (``diffhair export STYLE --out FILE``); the file name picks the format:

- ``.glb``: hair ribbons and the head as glTF 2.0, for engines (:mod:`.gltf`);
- ``.usda``, ``.usdc``, ``.usd``: the strands as USD Catmull-Rom curves and the head as a sphere,
  for Blender, Houdini and Omniverse (:mod:`.usd`, needs usd-core).
"""

from __future__ import annotations

from pathlib import Path

from ..errors import DiffhairError
from ..style import Style
from .gltf import export_glb, hair_ribbons, head_sphere
from .usd import SUFFIXES as USD_SUFFIXES
from .usd import export_usd, read_usd

WRITERS = {".glb": export_glb, **{s: export_usd for s in USD_SUFFIXES}}

__all__ = ["WRITERS", "export", "writer_for", "export_glb", "export_usd", "hair_ribbons", "head_sphere", "read_usd"]


def writer_for(out: str | Path):
    """The writer of the format ``out``'s suffix names (refused in one line where none does)."""
    writer = WRITERS.get(Path(out).suffix.lower())
    if writer is None:
        raise DiffhairError(f"--out {out}: expected a file name ending in {', '.join(WRITERS)}")
    return writer


def export(style: Style, out: str | Path) -> dict:
    """Write ``style`` in the format ``out``'s suffix names; returns the writer's summary."""
    return writer_for(out)(style, out)
