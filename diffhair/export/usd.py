"""Strands as USD curves (``diffhair export STYLE --out hair.usda|.usdc|.usd``): the interchange
Blender, Houdini and Omniverse import hair from.

One ``UsdGeomBasisCurves`` prim, ``/Hair/strands``, holds every strand as a cubic Catmull-Rom
curve through its control points with wrap ``pinned``: a reader adds the phantom points
P[-1] = 2 P[0] - P[1] and P[n] = 2 P[n-1] - P[n-2] (USD's definition of pinned), which are
diffhair's own ghost points (:func:`diffhair.spline.extend_with_ghosts`), so it draws the curve
diffhair renders, root and tip included. The points are those the renderer draws (strands that
dipped into the head moved out of it, as :func:`diffhair.model.build` settles them).

- ``widths``: one per control point (``vertex``), the strand's billboard width times the paper's
  profile f(t) at the point's arc-length fraction (diameters, as USD's widths are);
- ``primvars:displayColor``: one per curve (``uniform``), the hair's tone under the style's light
  at the strand's middle;
- ``/Hair/head``: a ``UsdGeomSphere`` in the first skin tone, and ``/Hair/body/capsule_K`` the
  body's capsules (the neck and shoulders, where the style has them), ``UsdGeomCapsule`` along Y
  turned and moved onto each capsule's axis;
- the stage is Y up, and ``metersPerUnit`` makes the head a real head's size (:data:`HEAD_RADIUS_M`);
  diffhair's units are the head's radius, which has no size of its own;
- the style file rides along as the ``/Hair`` prim's ``customData["diffhair:style"]`` (JSON), so
  :func:`read_usd` gives the style back.

Needs ``usd-core`` (``pip install 'diffhair[usd]'``).
"""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

import numpy as np

from ..errors import DiffhairError
from ..io import atomic_write_bytes
from ..model import build, particles, width_profile
from ..style import Style, style_from_dict, style_to_dict
from .common import HEAD_RADIUS_M, checked_out, lit_tones, point_fractions

SUFFIXES = (".usda", ".usdc", ".usd")


def _pxr():
    try:
        from pxr import Gf, Sdf, Usd, UsdGeom, Vt
    except ImportError:
        raise DiffhairError("USD export needs usd-core: pip install 'diffhair[usd]'") from None
    return Gf, Sdf, Usd, UsdGeom, Vt


def strand_curves(style: Style) -> dict[str, np.ndarray]:
    """Every strand's control points (flat, strand after strand), its count of points, each
    point's width and each strand's tone."""
    layout, hair, shading = build(style)
    points = np.asarray(hair.points, np.float64)
    counts = np.asarray(layout.counts)
    t, _, _ = point_fractions(points, counts)
    widths = np.asarray(hair.widths, np.float64)[:, None] * np.asarray(width_profile(t, layout.shift_x))
    real = np.arange(points.shape[1])[None, :] < counts[:, None]
    p = particles(layout, hair)
    middle = np.asarray(layout.first) + np.asarray(layout.size) // 2
    return {"points": points[real], "counts": counts, "widths": widths[real],
            "colors": lit_tones(np.asarray(p.normal)[middle], shading)}


def export_usd(style: Style, out: str | Path) -> dict:
    """Write ``style``'s strands and head as a USD stage (text for .usda, binary for .usdc and
    .usd), atomically, and return a summary."""
    out = checked_out(out, SUFFIXES)
    Gf, Sdf, Usd, UsdGeom, Vt = _pxr()
    c = strand_curves(style)
    stage = Usd.Stage.CreateInMemory()
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(stage, HEAD_RADIUS_M / style.head_radius)
    root = UsdGeom.Xform.Define(stage, "/Hair")
    stage.SetDefaultPrim(root.GetPrim())
    root.GetPrim().SetCustomDataByKey("diffhair:style", json.dumps(style_to_dict(style), separators=(",", ":")))

    curves = UsdGeom.BasisCurves.Define(stage, "/Hair/strands")
    curves.CreateTypeAttr(UsdGeom.Tokens.cubic)
    curves.CreateBasisAttr(UsdGeom.Tokens.catmullRom)
    curves.CreateWrapAttr(UsdGeom.Tokens.pinned)
    curves.CreateCurveVertexCountsAttr(Vt.IntArray([int(n) for n in c["counts"]]))
    points = Vt.Vec3fArray.FromNumpy(c["points"].astype(np.float32))
    curves.CreatePointsAttr(points)
    curves.CreateWidthsAttr(Vt.FloatArray.FromNumpy(c["widths"].astype(np.float32)))
    curves.SetWidthsInterpolation(UsdGeom.Tokens.vertex)
    color = curves.CreateDisplayColorPrimvar(UsdGeom.Tokens.uniform)
    color.Set(Vt.Vec3fArray.FromNumpy(c["colors"].astype(np.float32)))
    curves.CreateExtentAttr(UsdGeom.Curves.ComputeExtent(points, Vt.FloatArray.FromNumpy(c["widths"].astype(np.float32))))

    head = UsdGeom.Sphere.Define(stage, "/Hair/head")
    head.CreateRadiusAttr(float(style.head_radius))
    head.AddTranslateOp().Set(Gf.Vec3d(*map(float, style.head_center)))
    r = float(style.head_radius)
    head.CreateExtentAttr([(-r, -r, -r), (r, r, r)])
    head.CreateDisplayColorAttr([tuple(map(float, style.shading.skin_tones.colors[0]))])
    for k, cap in enumerate(np.asarray(style.body, np.float64).reshape(-1, 7)):
        _capsule(stage, f"/Hair/body/capsule_{k}", cap, style.shading.skin_tones.colors[0])

    # USD picks the format by the file name, so the layer is exported under the real suffix in
    # a scratch folder and its bytes written over ``out`` in one step.
    with tempfile.TemporaryDirectory(prefix="diffhair-usd-") as scratch:
        tmp = Path(scratch) / f"hair{out.suffix.lower()}"
        if not stage.GetRootLayer().Export(str(tmp)):
            raise DiffhairError(f"--out {out}: USD could not write the stage")
        atomic_write_bytes(out, tmp.read_bytes())
    return {"strands": int(len(c["counts"])), "points": int(len(c["points"])), "bytes": out.stat().st_size}


def _capsule(stage, path: str, cap: np.ndarray, color) -> None:
    """A UsdGeomCapsule (its axis Y, centred on the origin) turned from Y onto ``b - a`` and
    moved to the axis's middle."""
    Gf, _, _, UsdGeom, _ = _pxr()
    a, b, r = cap[0:3], cap[3:6], float(cap[6])
    axis = b - a
    length = float(np.linalg.norm(axis))
    prim = UsdGeom.Capsule.Define(stage, path)
    prim.CreateAxisAttr(UsdGeom.Tokens.y)
    prim.CreateHeightAttr(length)
    prim.CreateRadiusAttr(r)
    prim.CreateExtentAttr([(-r, -r - 0.5 * length, -r), (r, r + 0.5 * length, r)])
    prim.CreateDisplayColorAttr([tuple(map(float, color))])
    prim.AddTranslateOp().Set(Gf.Vec3d(*map(float, 0.5 * (a + b))))
    if length > 1e-12:
        prim.AddOrientOp().Set(Gf.Quatf(Gf.Rotation(Gf.Vec3d(0.0, 1.0, 0.0), Gf.Vec3d(*map(float, axis))).GetQuat()))


def read_usd(path: str | Path) -> tuple[Style, dict[str, np.ndarray]]:
    """The style a diffhair USD file carries, and its curves as written (points, counts, widths)."""
    _, _, Usd, UsdGeom, _ = _pxr()
    stage = Usd.Stage.Open(str(path))
    if stage is None:
        raise DiffhairError(f"{path}: not a USD file")
    text = stage.GetPrimAtPath("/Hair").GetCustomDataByKey("diffhair:style") if stage.GetPrimAtPath("/Hair") else None
    if not text:
        raise DiffhairError(f"{path}: not written by diffhair (no /Hair prim with its style)")
    curves = UsdGeom.BasisCurves(stage.GetPrimAtPath("/Hair/strands"))
    return style_from_dict(json.loads(text)), {
        "points": np.asarray(curves.GetPointsAttr().Get(), np.float64),
        "counts": np.asarray(curves.GetCurveVertexCountsAttr().Get()),
        "widths": np.asarray(curves.GetWidthsAttr().Get(), np.float64)}
