"""The examples/ scripts run, each as a user runs it (in a subprocess, at small sizes where they
take one). The batch fit runs in CI; the scripts that make the docs' pictures take minutes
together and run under ``pytest -m examples`` (tests/test_cli_paths.py checks in CI that what
they import exists, and tests/test_fit.py runs examples/fit_drawing.py and, on its fits,
examples/make_fit_pictures.py)."""

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from diffhair.templates import TEMPLATES

ROOT = Path(__file__).resolve().parents[1]


def _example(script: str, *args) -> str:
    r = subprocess.run([sys.executable, str(ROOT / "examples" / script), *map(str, args)], capture_output=True,
                       text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr[-3000:]
    return r.stdout


def _size(path: Path) -> tuple[int, int]:
    with Image.open(path) as im:
        return im.size


@pytest.mark.slow
def test_the_batch_example_fits_every_drawing_of_a_folder(tmp_path):
    """``examples/fit_batch.py``: one line per drawing, the masks and line art of a folder left
    out, a folder of outputs per drawing. The options are those of tests/test_faults.py's
    bit-for-bit fit (bob at 64 px), whose compiled steps are then in the shared cache."""
    folder = tmp_path / "drawings"
    folder.mkdir()
    for name in ("bob.png", "bob.hair.png", "bob.lines.png"):
        (folder / name).write_bytes((ROOT / "docs" / "drawings" / name).read_bytes())
    (folder / "notes.txt").write_text("not a drawing")
    said = _example("fit_batch.py", folder, "--out", tmp_path / "out", "--template", "bob", "--steps", "4",
                    "--size", "64")
    lines = said.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("bob.png: bob, hair IoU "), said
    assert float(lines[0].split("hair IoU ")[1].split(",")[0]) > 0.5
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["bob"]
    report = json.loads((tmp_path / "out" / "bob" / "report.json").read_text())
    assert report["steps"] == 4 and report["template"] == "bob"


@pytest.mark.examples
def test_the_template_pictures_example(tmp_path):
    said = _example("render_templates.py", "--size", "96", "--out", tmp_path)
    assert said.split() == [w for name in TEMPLATES for w in ("rendered", name)]
    for name in TEMPLATES:
        assert _size(tmp_path / f"template_{name}.png") == (4 * 96, 96)  # front, turned, ink, highlight
    assert _size(tmp_path / "templates.png") == (4 * 96, 96 * len(TEMPLATES))


@pytest.mark.examples
def test_the_shading_example_moves_the_highlight_towards_the_target():
    said = _example("tune_highlight.py")
    cost = re.search(r"shading cost ([0-9.]+) -> ([0-9.]+)", said)
    overlap = re.search(r"highlight IoU with the target: ([0-9.]+) -> ([0-9.]+)", said)
    assert cost and overlap, said
    assert float(cost[2]) < float(cost[1]) and float(overlap[2]) > float(overlap[1]), said


@pytest.mark.examples
def test_the_realtime_pictures_example(tmp_path):
    _example("make_gl_pictures.py", "--out", tmp_path, "--size", "128", "--frames", "4")
    parity = json.loads((tmp_path / "parity.json").read_text())
    assert parity["size"] == 128 and sorted(parity["templates"]) == sorted(TEMPLATES)
    for name, score in parity["templates"].items():
        assert score["hair_iou"] >= 0.9, (name, score)  # the two backends draw the same hair
    assert _size(tmp_path / "parity.png") == (3 * 128, 128 * len(TEMPLATES))
    for gif in ("long-sway.gif", "spiky-wind.gif"):
        with Image.open(tmp_path / gif) as im:
            assert im.n_frames == 4 and im.size == (256, 256)


@pytest.mark.examples
def test_the_look_sheets_example(tmp_path):
    _example("make_look_pictures.py", "--out", tmp_path)
    for scene in ("beads", "balloons", "tones", "boundaries", "lone_marks", "radial"):
        with Image.open(tmp_path / f"{scene}.png") as im:
            sheet = np.asarray(im)
        assert (sheet[..., :3].min(axis=-1) < 200).mean() > 0.02, scene  # the GL and JAX cells drawn
    sweep = json.loads((tmp_path / "threshold.json").read_text())["after"]
    assert sweep["max |grad - fd|"] < 0.1 * sweep["max |fd|"], sweep  # the highlight's gradient is right


@pytest.mark.examples
def test_the_bench_comparison_example_pairs_this_tree_with_a_revision():
    """``examples/bench_compare.py``: HEAD exported and benchmarked in turn with this tree, the
    warm-up pair dropped; the same code gives ratios near 1 (this VM drifts by a third)."""
    said = json.loads(_example("bench_compare.py", "HEAD", "--only", "gl", "--pairs", "2", "--json"))
    assert said["revision"] == "HEAD" and said["pairs"] == 1
    fps = said["figures"]["gl_fps"]
    assert fps["better"] == "higher" and fps["this"] > 0 and fps["revision"] > 0
    assert 0.5 < fps["ratio"] < 2.0


def test_the_eval_comparison_example_pairs_two_runs_by_seed(tmp_path):
    """``examples/compare_evals.py`` on two eval folders (written here as ``diffhair eval``
    writes them): every shared seed is a row, worst of the second run first, the means are the
    runs' own, and the sheet has a strip a drawing."""
    runs = {"before": {1: 0.5, 2: 0.9, 3: 0.7}, "after": {1: 0.8, 2: 0.95, 3: 0.6, 4: 0.9}}
    for name, ious in runs.items():
        drawings = []
        for seed, v in ious.items():
            fit_dir = tmp_path / name / f"color-{seed}" / "fit"
            fit_dir.mkdir(parents=True)
            Image.new("RGB", (32, 32), (200, 100, 50)).save(fit_dir.parent / "drawing.png")
            Image.new("RGBA", (32, 32), (0, 0, 0, 0)).save(fit_dir / "render.png")
            drawings.append({"seed": seed, "kind": "color", "traits": {"style": "bob"}, "template": "bob",
                             "hair_iou": v, "silhouette_chamfer_px": 10 * (1 - v), "seconds": 60.0})
        (tmp_path / name / "summary.json").write_text(json.dumps({"summary": {}, "drawings": drawings}))
    said = _example("compare_evals.py", tmp_path / "before", tmp_path / "after", "--out", tmp_path / "sheet.png")
    rows = [ln for ln in said.splitlines() if re.match(r"\| \d", ln)]
    assert [int(ln.split("|")[1]) for ln in rows] == [3, 1, 2]  # seed 4 is in one run only
    assert "0.500 -> 0.800" in rows[1]
    assert "hair IoU mean 0.700" in said and "hair IoU mean 0.783" in said
    assert _size(tmp_path / "sheet.png")[1] == 3 * 192 + 2 * 4
