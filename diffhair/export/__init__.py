"""Exporting a style (``diffhair export STYLE --out FILE``); the file name picks the format:

- ``.glb``: the hair ribbons skinned to chains of joints with spring bones and MToon
  (VRMC_springBone, VRMC_materials_mtoon), and the head, for engines and three-vrm (:mod:`.gltf`);
- ``.vrm``: the same on a minimal humanoid, a VRM 1.0 or 0.x avatar (:mod:`.vrm`);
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
from .vrm import export_vrm

WRITERS = {".glb": export_glb, ".vrm": export_vrm, **{s: export_usd for s in USD_SUFFIXES}}

__all__ = ["WRITERS", "export", "export_glb", "export_usd", "export_vrm", "hair_ribbons", "head_sphere", "read_usd",
           "writer_for"]


def writer_for(out: str | Path, vrm: int | None = None, max_bones: int | None = None):
    """The writer of the format ``out``'s suffix names, with the options that format takes
    (refused in one line where the suffix is unknown or an option does not apply to it)."""
    suffix = Path(out).suffix.lower()
    writer = WRITERS.get(suffix)
    if writer is None:
        raise DiffhairError(f"--out {out}: expected a file name ending in {', '.join(WRITERS)}")
    if vrm is not None and writer is not export_vrm:
        raise DiffhairError(f"--vrm {vrm}: the VRM version applies to a .vrm file, not {suffix}")
    if max_bones is not None and writer is export_usd:
        raise DiffhairError(f"--max-bones {max_bones}: bones apply to .glb and .vrm files, not {suffix}")
    if writer is export_vrm:
        return lambda style, out: export_vrm(style, out, 1 if vrm is None else vrm, max_bones)
    if writer is export_glb:
        return lambda style, out: export_glb(style, out, max_bones)
    return writer


def export(style: Style, out: str | Path, vrm: int | None = None, max_bones: int | None = None) -> dict:
    """Write ``style`` in the format ``out``'s suffix names; returns the writer's summary."""
    return writer_for(out, vrm, max_bones)(style, out)
