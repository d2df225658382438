"""Command-line paths the other tests leave out, each run end to end as a user types it: the
diffuse and depth layers, the view angles, the motions, fit's --mode lines/--init/--seed and
bench --only gl|demo; and what the examples/ scripts import (tests/test_examples.py runs them)."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from diffhair.cli import main

ROOT = Path(__file__).resolve().parents[1]

# Two straight locks hanging beside the head (radius 1, which hides neither): a long one in front
# of it (z > 0, towards the default camera) on the left, a short one behind it on the right.
TWO_LOCKS = {"format": "diffhair-style", "version": 1, "head": {"center": [0, 0, 0], "radius": 1},
             "model": {"particles": 200},
             "strands": [{"points": [[-1.4, 0.8, 0.6], [-1.4, 0.0, 0.6], [-1.4, -0.8, 0.6]], "width": 0.5},
                         {"points": [[1.4, 0.8, -0.6], [1.4, 0.4, -0.6], [1.4, 0.0, -0.6]], "width": 0.5}]}


def _render(tmp_path, layer: str, *extra: str) -> np.ndarray:
    style = tmp_path / "locks.json"
    style.write_text(json.dumps(TWO_LOCKS))
    out = tmp_path / f"{layer}{'_'.join(extra)}.png"
    assert main(["render", str(style), "--out", str(out), "--size", "96", "--layer", layer, *extra]) == 0
    with Image.open(out) as im:
        return np.asarray(im)


def _locks(depth: np.ndarray) -> list[tuple[float, int]]:
    """(mean depth gray, height in rows) of the hair on the image's left and right halves."""
    out = []
    for half in (depth[:, :48], depth[:, 48:]):
        rows = np.nonzero((half > 0).any(1))[0]
        out.append((half[half > 0].mean() / 255.0, int(rows.max() - rows.min() + 1)))
    return out


def test_the_depth_layer_is_bright_near_and_turns_with_yaw(tmp_path):
    front = _render(tmp_path, "depth")
    assert front.ndim == 2 and (front == 0).mean() > 0.5  # nothing drawn is 0
    assert front.max() == 255 and front[front > 0].min() == 32  # the farthest hair is not nothing
    (gray_l, tall_l), (gray_r, tall_r) = _locks(front)
    assert gray_l > gray_r + 0.3 and tall_l > 1.5 * tall_r  # the long lock, in front, is the nearer
    (gray_l, tall_l), (gray_r, tall_r) = _locks(_render(tmp_path, "depth", "--yaw", "180"))
    assert gray_l > gray_r + 0.3 and tall_r > 1.5 * tall_l  # from behind: the short one is, on the left
    np.testing.assert_allclose(_render(tmp_path, "depth", "--yaw", "360").astype(float), front.astype(float),
                               atol=2.0)


def test_pitch_looks_down_on_hanging_locks(tmp_path):
    (_, tall), _ = _locks(_render(tmp_path, "depth"))
    (_, seen_from_above), _ = _locks(_render(tmp_path, "depth", "--pitch", "80"))
    assert seen_from_above < 0.5 * tall, (seen_from_above, tall)  # the long lock, foreshortened


def test_the_diffuse_layer_is_the_toon_tones_without_ink(tmp_path):
    from diffhair.style import Shading

    img = _render(tmp_path, "diffuse").astype(np.float64) / 255.0
    tones = np.asarray(Shading().hair_tones.colors)
    drawn = img.sum(-1) > 0
    nearest = np.abs(img[drawn][:, None, :] - tones[None]).max(-1).min(1)
    assert drawn.mean() > 0.03 and np.mean(nearest < 2.5 / 255) > 0.97  # flat hair tones, no ink


@pytest.mark.parametrize("motion", ["sway", "nod"])
def test_animate_every_head_motion(tmp_path, motion):
    style = tmp_path / "bob.json"
    assert main(["templates", "--export", "bob", str(style)]) == 0
    gif = tmp_path / f"{motion}.gif"
    assert main(["animate", str(style), "--out", str(gif), "--frames", "6", "--motion", motion, "--size", "64"]) == 0
    with Image.open(gif) as im:
        frames = []
        for i in range(im.n_frames):
            im.seek(i)
            frames.append(np.asarray(im.convert("RGB"), np.float64))
    assert len(frames) == 6
    assert max(np.abs(f - frames[0]).mean() for f in frames[1:]) > 1.0  # the hair moves


BOB_LINES = ROOT / "docs" / "drawings" / "bob.lines.png"


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "diffhair.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=600)


@pytest.mark.slow
def test_fit_line_art_from_a_style_with_a_seed(tmp_path):
    """fit --mode lines --init --seed as typed: the options reach the fit (its report says so).
    (--resume with more --steps: tests/test_faults.py.)"""
    start = tmp_path / "start.json"
    assert main(["templates", "--export", "long", str(start)]) == 0
    out = tmp_path / "fit"
    r = _cli("fit", BOB_LINES, "--out", out, "--mode", "lines", "--init", start, "--seed", "7", "--size", "64",
             "--head-box", "151,145,361,355", "--steps", "3")
    assert r.returncode == 0, r.stderr
    report = json.loads((out / "report.json").read_text())
    assert report["template"] == "init" and report["mode"] == "lines" and report["options"]["seed"] == 7
    assert report["options"]["init"] is not None and report["steps"] == 3
    assert report["hair_iou"] > 0.3  # the long style pulled towards bob's lines, not lost


def test_bench_only_gl_reports_the_frame_rates(monkeypatch, capsys):
    """The real GL bench through the command line, on fewer frames and one scale (the full one
    runs 240 frames at three scales; docs/performance.md has its figures)."""
    from diffhair.gl import bench as gl_bench

    full = gl_bench.run_gl_bench
    monkeypatch.setattr(gl_bench, "run_gl_bench", lambda: full(frames=12, scale=(2_000,)))
    assert main(["bench", "--only", "gl", "--json"]) == 0
    d = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert "jax_fwd_ms" not in d and "demo_s" not in d  # --only gl runs only the GL bench
    assert d["gl_fps"] > 0 and d["gl_frame_ms"] > 0 and d["gl_particles"] > 1000 and d["gl_specular_points"] > 0
    assert set(d["gl_fps_scale"]) == {"2000"} and d["gl_size"] == 512 and d["gl_renderer"]


def test_bench_only_demo_times_a_default_fit_of_the_bundled_drawing(monkeypatch, capsys):
    """What the demo bench measures, through the command line: one fit of the packaged demo
    drawing with the demo's head box and default options, its wall time and the compiling in
    it. The fit itself is a stand-in here that compiles one program (the real one takes minutes,
    and the fit is tested on its own); the figures must come from what it did."""
    from importlib.resources import files
    from types import SimpleNamespace

    import jax
    import jax.numpy as jnp

    from diffhair.cli import DEMO_HEAD_BOX
    from diffhair.fit import FitOptions, run

    seen = []

    def stand_in(drawing, out, options, **kw):
        seen.append((Path(drawing), options, Path(out).is_dir()))
        jax.block_until_ready(jax.jit(lambda x: jnp.sin(x) * 3.0 + len(seen))(jnp.arange(7.0)))  # a fresh compile
        jax.monitoring.record_event_duration_secs("/jax/core/compile/backend_compile_duration", 0.75)  # and a slow one
        return SimpleNamespace(report={"hair_iou": 0.9374, "template": "bob", "steps": 150})

    monkeypatch.setattr(run, "fit", stand_in)
    assert main(["bench", "--only", "demo", "--json"]) == 0
    d = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert "jax_fwd_ms" not in d and "gl_fps" not in d  # --only demo runs only the demo
    assert (d["demo_hair_iou"], d["demo_template"], d["demo_steps"]) == (0.937, "bob", 150)
    assert 0.75 <= d["demo_compile_s"] < 5.0 and d["demo_s"] >= 0 and d["peak_rss_mb"] > 100
    [(drawing, options, had_folder)] = seen
    assert drawing == Path(str(files("diffhair") / "data" / "demo.png")) and had_folder
    assert drawing.read_bytes() == (ROOT / "docs" / "drawings" / "bob.png").read_bytes()
    assert options == FitOptions(head_box=DEMO_HEAD_BOX)


@pytest.mark.parametrize("script", sorted(p.name for p in (ROOT / "examples").glob("*.py")))
def test_the_examples_use_only_what_diffhair_has(script):
    """What makes the examples/ scripts rot is the API moving under them, and the ones that make
    the docs' pictures run only under ``pytest -m examples`` (tests/test_examples.py): every name
    they import from diffhair must exist, and every script must compile."""
    import ast
    import importlib
    import importlib.util

    source = (ROOT / "examples" / script).read_text()
    tree = ast.parse(source, script)
    compile(tree, script, "exec")
    checked = 0
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == "diffhair":
            module = importlib.import_module(node.module)
            for alias in node.names:
                assert hasattr(module, alias.name) or importlib.util.find_spec(f"{node.module}.{alias.name}"), \
                    f"{script}: from {node.module} import {alias.name}"
                checked += 1
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] == "diffhair":
                    importlib.import_module(alias.name)
                    checked += 1
    assert checked > 0, f"{script} uses nothing of diffhair?"

