import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from diffhair.cli import main
from diffhair.templates import TEMPLATES


def test_templates_lists_names_first(capsys):
    assert main(["templates"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert [ln.split()[0] for ln in lines] == list(TEMPLATES)


@pytest.mark.parametrize("name", list(TEMPLATES))
def test_export_and_render_every_template(tmp_path, name):
    style = tmp_path / f"{name}.json"
    assert main(["templates", "--export", name, str(style)]) == 0
    assert json.loads(style.read_text())["name"] == name
    out = tmp_path / "c.png"
    assert main(["render", str(style), "--out", str(out), "--size", "96,80", "--backend", "jax"]) == 0
    img = np.asarray(Image.open(out))
    assert img.shape == (80, 96, 4)
    assert (img[..., 3] > 128).mean() > 0.15  # hair and head (the head alone covers 0.106; bob 0.19)
    hair = tmp_path / "h.png"
    assert main(["render", str(style), "--out", str(hair), "--size", "96,80", "--backend", "jax", "--layer", "hair"]) == 0
    assert (np.asarray(Image.open(hair))[..., 3] > 128).mean() > 0.05  # the hair alone (spiky 0.094)


def test_render_layers_and_head_box(tmp_path):
    style = tmp_path / "bob.json"
    main(["templates", "--export", "bob", str(style)])
    for layer, shape in (("hair", (64, 64, 4)), ("outline", (64, 64)), ("highlight", (64, 64))):
        out = tmp_path / f"{layer}.png"
        assert main(["render", str(style), "--out", str(out), "--size", "64", "--layer", layer,
                     "--head-box", "16,16,48,48"]) == 0
        img = np.asarray(Image.open(out))
        assert img.shape == shape and img.dtype == np.uint8
    ink = np.asarray(Image.open(tmp_path / "outline.png"))
    assert ink.max() == 255 and (ink > 128).mean() < 0.3
    # The head box places the head: moved by 12 pixels, the hair moves with it.
    centres = []
    for box in ("14,18,46,50", "26,18,58,50"):
        out = tmp_path / f"hair-{box}.png"
        assert main(["render", str(style), "--out", str(out), "--size", "80", "--layer", "hair", "--head-box", box]) == 0
        ys, xs = np.nonzero(np.asarray(Image.open(out))[..., 3] > 128)
        centres.append((xs.mean(), ys.mean()))
    assert abs(centres[1][0] - centres[0][0] - 12.0) < 1.5 and abs(centres[1][1] - centres[0][1]) < 1.0, centres


def _run(*args):
    return subprocess.run([sys.executable, "-m", "diffhair.cli", *args], capture_output=True, text=True)


@pytest.mark.parametrize("args,needle", [
    (["render", "missing.json", "--out", "x.png"], "missing.json: cannot read style file"),
    (["render", "{style}", "--out", "x.png", "--head-box", "1,2,3"], "--head-box: expected four"),
    (["render", "{style}", "--out", "x.png", "--head-box", "900,900,990,990"], "outside the 512x512 image"),
    (["render", "{style}", "--out", "x.png", "--size", "0"], "--size"),
    (["render", "{style}", "--out", "nowhere/x.png"], "folder nowhere does not exist"),
    (["render", "{bad}", "--out", "x.png"], "strands[0].points: needs at least 2 points, got 1"),
    (["templates", "--export", "afro", "x.json"], "unknown template 'afro'"),
])
def test_bad_input_is_one_line_and_exit_2(tmp_path, args, needle):
    style = tmp_path / "s.json"
    main(["templates", "--export", "bob", str(style)])
    bad = tmp_path / "bad.json"
    d = json.loads(style.read_text())
    d["strands"][0]["points"] = d["strands"][0]["points"][:1]
    bad.write_text(json.dumps(d))
    args = [a.format(style=style, bad=bad) for a in args]
    r = subprocess.run([sys.executable, "-m", "diffhair.cli", *args], capture_output=True, text=True, cwd=tmp_path)
    assert r.returncode == 2, r.stderr
    assert needle in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr


@pytest.mark.slow
def test_bench_json_reports_the_spec_figures():
    r = subprocess.run([sys.executable, "-m", "diffhair.cli", "bench", "--json", "--only", "jax", "--repeats", "2"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout.strip().splitlines()[-1])
    for key in ("jax_compile_s", "jax_fwd_ms", "jax_fwd_bwd_ms", "peak_rss_mb", "hair_coverage",
                "splats_per_pixel", "overflow"):
        assert key in d
    assert d["particles"] == 2000 and d["size"] == 256 and d["overflow"] == 0
    assert d["hair_coverage"] > 0.2 and d["splats_per_pixel"] > 5


def _cli(*args, cwd=None):
    r = subprocess.run([sys.executable, "-m", "diffhair.cli", *args], capture_output=True, text=True, cwd=cwd)
    return r.returncode, r.stderr.strip().splitlines()


def test_fit_answers_bad_input_with_one_line(tmp_path):
    corrupt = tmp_path / "corrupt.png"
    corrupt.write_bytes(b"\x89PNG\r\n\x1a\n" + b"\x00" * 40)
    white = tmp_path / "white.png"
    Image.fromarray(np.full((64, 64, 3), 255, np.uint8)).save(white)
    drawing = Path(__file__).resolve().parents[1] / "docs" / "drawings" / "bob.png"
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    cases = [
        (["fit", str(corrupt), "--out", str(tmp_path / "o1")], "corrupt.png"),
        (["fit", str(white), "--out", str(tmp_path / "o2")], "no hair"),
        (["fit", str(drawing), "--out", str(tmp_path / "o3"), "--head-box", "400,400,900,900"], "--head-box"),
        (["fit", str(drawing), "--out", str(tmp_path / "o4"), "--head-box", "1,2,3"], "--head-box"),
        (["fit", str(drawing), "--out", str(blocker / "sub")], "--out"),
        (["fit", str(tmp_path / "missing.png"), "--out", str(tmp_path / "o5")], "missing.png"),
        (["fit", str(drawing), "--out", str(tmp_path / "o6"), "--template", "afro"], "--template"),
        (["fit", str(drawing), "--out", str(tmp_path / "o7"), "--resume"], "checkpoint"),
    ]
    for args, needle in cases:
        code, err = _cli(*args)
        assert code == 2 and len(err) == 1, (args, err)
        assert err[0].startswith("diffhair: error:") and needle in err[0], (args, err)
    assert not (tmp_path / "o2" / "style.json").exists()
