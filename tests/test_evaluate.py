"""The generated-drawing benchmark (fit/evaluate.py, ``diffhair eval``)."""

import json

import numpy as np
import pytest
from PIL import Image

from diffhair.cli import main
from diffhair.style import load_style
from diffhair.fit.drawings import generate
from diffhair.fit.evaluate import EvalOptions, contact_sheet, summarise, table
from diffhair.fit.metrics import iou


def _row(seed, hair_iou, colour, status="done"):
    rgb = np.broadcast_to(np.asarray(colour, float), (16, 16, 3)).copy()
    mask = np.zeros((16, 16), bool)
    return {"seed": seed, "kind": "color", "given": "truth", "traits": {"style": "bob", "hair": "brown"},
            "status": status, "error": "" if status == "done" else "no hair", "hair_iou": hair_iou,
            "silhouette_chamfer_px": 10 * (1 - hair_iou) if status == "done" else float("inf"),
            "outline_chamfer_px": float("nan"), "seconds": 5.0, "template": "bob", "_sheet": (rgb, mask, mask, rgb)}


def test_summary_table_and_sheet_put_the_worst_fit_first():
    rows = [_row(1, 0.9, (1, 0, 0)), _row(2, 0.0, (0, 0, 1), status="failed"), _row(3, 0.6, (0, 1, 0))]
    s = summarise(rows)
    assert s["hair_iou_worst"] == 0.0 and s["failed"] == 1 and s["below_0.75"] == 2
    assert s["hair_iou_mean"] == pytest.approx(0.5)
    assert s["silhouette_chamfer_mean_px"] == pytest.approx(2.5)  # the failed fit's infinity left out of the mean
    assert s["silhouette_chamfer_worst_px"] == float("inf")
    body = [ln for ln in table(rows, s, EvalOptions(count=3)).splitlines() if ln.startswith("| ") and ln[2].isdigit()]
    assert [int(ln.split("|")[1]) for ln in body] == [2, 3, 1]
    sheet = contact_sheet(rows, cell=32)
    assert sheet.shape == (3 * 32 + 2 * 4, 3 * 32, 3)
    firsts = [sheet[y + 28, 2] for y in (0, 36, 72)]  # below the caption, in the drawing's panel
    assert np.allclose(firsts, [(0, 0, 1), (0, 1, 0), (1, 0, 0)], atol=0.02)


@pytest.mark.slow
def test_eval_cli_fits_generated_drawings_and_scores_them_against_their_truth(tmp_path, capsys):
    out = tmp_path / "ev"
    assert main(["eval", "--generated", "1", "--seed", "5", "--out", str(out), "--steps", "1", "--size", "64",
                 "--template", "bob", "--head", "cranium", "--no-grow", "--body", "auto"]) == 0
    assert "hair IoU mean" in capsys.readouterr().out
    report = json.loads((out / "summary.json").read_text())
    (row,) = report["drawings"]
    assert row["seed"] == 5 and row["status"] == "done"
    # The score is the fit's own render against the generator's truth, not the fit's view of it.
    truth = generate(5, 512, "color")
    with Image.open(out / "color-5" / "drawing.png") as im:
        drawn = np.asarray(im.convert("RGB"), float) / 255
    assert np.abs(drawn - truth.rgb).max() < 1 / 255 + 1e-9
    with Image.open(out / "color-5" / "fit" / "hair.png") as im:
        rendered = np.asarray(im)[..., 3] > 127
    assert row["hair_iou"] == pytest.approx(iou(rendered, truth.hair), abs=0.01)
    assert 0.3 < row["hair_iou"] < 1.0 and row["template"] == "bob"
    # The fit stood on the cranium: a disc on the chin, larger than the face box it was given.
    fit_report = json.loads((out / "color-5" / "fit" / "report.json").read_text())
    assert fit_report["options"]["grow"] is False and fit_report["grow"] == []  # --no-grow reached the fit
    face, skull = fit_report["head_box"], fit_report["cranium_box"]
    assert np.allclose(face, truth.face_box, atol=0.01) and abs(skull[3] - face[3]) < 0.2
    assert skull[2] - skull[0] > 1.1 * (face[2] - face[0])
    # The drawing shows shoulders under the chin with the hair cut off by the clothes: --body
    # auto puts the bust there (--body reached the fit), and the style records it.
    assert fit_report["options"]["body"] == "auto" and fit_report["body"] == "bust"
    assert len(load_style(out / "color-5" / "fit" / "style.json").body) == 5
    assert (out / "summary.md").read_text().count("| 5 |") == 1
    with Image.open(out / "sheet.png") as im:
        assert im.size == (3 * 192, 192)


def test_eval_refuses_bad_counts_and_seeds(capsys, tmp_path):
    for argv, needle in ((["--generated", "0"], "--generated 0"), (["--generated", "2", "--seed", "-3"], "--seed -3"),
                         (["--generated", "1", "--template", "afro"], "--template afro")):
        assert main(["eval", *argv, "--out", str(tmp_path / "x")]) == 2
        err = capsys.readouterr().err.strip()
        assert err.count("\n") == 0 and err.startswith("diffhair: error:") and needle in err, err
    assert not (tmp_path / "x").exists()
