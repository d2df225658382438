"""USD export (issue 17, part 4): the strands as pinned Catmull-Rom BasisCurves, read back with
usd-core itself, drawing the curve diffhair renders; bad output answered in one line."""

import importlib.util
import sys

import numpy as np
import pytest

from diffhair import build, template
from diffhair.cli import main
from diffhair.export import read_usd
from diffhair.model import particles
from diffhair.spline import SAMPLES_PER_SEGMENT, dense_curve
from diffhair.style import save_style, style_to_dict
from diffhair.templates import TEMPLATES

from .needs import missing


@pytest.fixture(autouse=True)
def _usd():
    if importlib.util.find_spec("pxr") is None:
        missing("usd-core is not installed (pip install 'diffhair[usd]')")


def _export(tmp_path, name: str, suffix: str):
    style = tmp_path / f"{name}.json"
    save_style(template(name), style)
    out = tmp_path / f"{name}{suffix}"
    assert main(["export", str(style), "--out", str(out)]) == 0
    return out


def _pinned_catmull_rom(points: np.ndarray, samples: int) -> np.ndarray:
    """USD's pinned cubic Catmull-Rom curve through ``points``, evaluated densely (written from
    the UsdGeomBasisCurves documentation, not from diffhair's spline)."""
    ext = np.concatenate([[2 * points[0] - points[1]], points, [2 * points[-1] - points[-2]]])
    u = np.linspace(0.0, 1.0, samples, endpoint=False)[:, None]
    basis = 0.5 * np.stack([-u ** 3 + 2 * u ** 2 - u, 3 * u ** 3 - 5 * u ** 2 + 2, -3 * u ** 3 + 4 * u ** 2 + u,
                            u ** 3 - u ** 2], axis=1)  # (samples, 4, 1)
    segs = [np.sum(basis * ext[i:i + 4][None], axis=1) for i in range(len(points) - 1)]
    return np.concatenate(segs + [points[-1:]])


def test_every_template_reads_back_as_the_curves_it_renders(tmp_path):
    from pxr import Usd, UsdGeom

    for name, suffix in ((n, x) for n in TEMPLATES for x in (".usda", ".usdc")):  # text and binary
        out = _export(tmp_path, name, suffix)
        stage = Usd.Stage.Open(str(out))
        assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.y
        assert UsdGeom.GetStageMetersPerUnit(stage) == pytest.approx(0.09 / template(name).head_radius)
        curves = UsdGeom.BasisCurves(stage.GetPrimAtPath("/Hair/strands"))
        assert (curves.GetTypeAttr().Get(), curves.GetBasisAttr().Get(), curves.GetWrapAttr().Get()) == (
            "cubic", "catmullRom", "pinned")
        assert curves.GetWidthsInterpolation() == "vertex"
        counts = np.asarray(curves.GetCurveVertexCountsAttr().Get())
        points = np.asarray(curves.GetPointsAttr().Get(), np.float64)
        widths = np.asarray(curves.GetWidthsAttr().Get(), np.float64)
        colors = np.asarray(UsdGeom.PrimvarsAPI(curves).GetPrimvar("displayColor").Get())

        layout, hair, _ = build(template(name))
        np.testing.assert_array_equal(counts, layout.counts)
        assert len(points) == len(widths) == counts.sum() and len(colors) == len(counts)
        ends = np.cumsum(counts)
        starts = ends - counts
        width = np.asarray(particles(layout, hair).width, np.float64)
        dense, _ = dense_curve(np.asarray(hair.points, np.float64), layout.counts, xp=np)
        for s, (a, b) in enumerate(zip(starts, ends)):
            np.testing.assert_allclose(points[a:b], np.asarray(hair.points)[s, :counts[s]], atol=1e-6)
            # The curve USD draws is diffhair's spline, ends included (the particles lie on it).
            n = (counts[s] - 1) * SAMPLES_PER_SEGMENT
            np.testing.assert_allclose(_pinned_catmull_rom(points[a:b], SAMPLES_PER_SEGMENT)[:n], dense[s, :n],
                                       atol=1e-5)
            mine = slice(layout.first[s], layout.first[s] + layout.size[s])
            # Widths: the particles' at the root and the tip (the profile's ends).
            assert widths[a] == pytest.approx(width[mine][0], rel=1e-3) and widths[b - 1] == pytest.approx(0, abs=1e-6)
            assert np.all(widths[a:b - 1] > 0)

        head = UsdGeom.Sphere(stage.GetPrimAtPath("/Hair/head"))
        assert head.GetRadiusAttr().Get() == pytest.approx(template(name).head_radius)
        style, _ = read_usd(out)
        assert style_to_dict(style) == style_to_dict(template(name))


def test_usd_bad_output_is_one_line_and_exit_2(tmp_path, capsys, monkeypatch):
    style = tmp_path / "bob.json"
    save_style(template("bob"), style)
    assert main(["export", str(style), "--out", str(tmp_path / "no" / "x.usda")]) == 2
    (tmp_path / "ro").mkdir()
    (tmp_path / "ro").chmod(0o555)
    try:
        code = main(["export", str(style), "--out", str(tmp_path / "ro" / "x.usdc")])
        if code == 0:  # root writes anywhere
            assert (tmp_path / "ro" / "x.usdc").exists()
        else:
            assert code == 2 and list((tmp_path / "ro").iterdir()) == []  # nothing half written
    finally:
        (tmp_path / "ro").chmod(0o755)
    monkeypatch.setitem(sys.modules, "pxr", None)  # usd-core missing
    assert main(["export", str(style), "--out", str(tmp_path / "x.usda")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "folder" in err[0] and err[-1].endswith("USD export needs usd-core: pip install 'diffhair[usd]'"), err
    assert not (tmp_path / "x.usda").exists()


def test_a_body_is_written_as_capsules_on_its_axes(tmp_path):
    from pxr import Gf, Usd, UsdGeom

    from diffhair.body import bust

    style = template("long")
    caps = bust(style.head_center, style.head_radius)
    path = tmp_path / "bust.json"
    save_style(style.replace(body=tuple(map(tuple, caps))), path)
    out = tmp_path / "bust.usda"
    assert main(["export", str(path), "--out", str(out)]) == 0
    stage = Usd.Stage.Open(str(out))
    for k, (ax, ay, az, bx, by, bz, r) in enumerate(caps):
        prim = UsdGeom.Capsule(stage.GetPrimAtPath(f"/Hair/body/capsule_{k}"))
        assert prim and prim.GetRadiusAttr().Get() == pytest.approx(r)
        h = prim.GetHeightAttr().Get()
        world = UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(Usd.TimeCode.Default())
        ends = [np.array(world.Transform(Gf.Vec3d(0.0, s * 0.5 * h, 0.0))) for s in (-1, 1)]
        np.testing.assert_allclose(ends, [[ax, ay, az], [bx, by, bz]], atol=1e-5)
    assert read_usd(out)[0].body == style.replace(body=tuple(map(tuple, caps))).body
