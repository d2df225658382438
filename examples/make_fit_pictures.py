"""Fit the three example drawings and write the pictures the README and docs/fitting.md show:
docs/images/fits/NAME.compare.png (drawing | fit | overlay, from the fit's own compare.png),
NAME.turn.png (the fit at -30, 0 and +30 degrees of yaw) and docs/images/fits/summary.json (the
scores against the SVG ground truth).

    python examples/make_fit_pictures.py
"""

import json
import shutil
from pathlib import Path

import numpy as np
from PIL import Image

from diffhair import build, head_camera
from diffhair.fit import FitOptions, fit
from diffhair.fit.metrics import iou, silhouette_chamfer
from diffhair.io import save_png
from diffhair.render import Renderer, Sharpness

ROOT = Path(__file__).resolve().parents[1]
DRAWINGS = ROOT / "docs" / "drawings"
OUT = ROOT / "docs" / "images" / "fits"
EXAMPLES = {"bob": ("bob.png", (151, 145, 361, 355)), "long": ("long.png", (161, 120, 351, 310)),
            "swept": ("swept.jpg", (150, 140, 330, 320))}


def main() -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    summary = {}
    for name, (file, box) in EXAMPLES.items():
        work = ROOT / "out" / "fits" / name
        result = fit(DRAWINGS / file, work, FitOptions(head_box=box), progress=False)
        shutil.copy(work / "compare.png", OUT / f"{name}.compare.png")
        shutil.copy(work / "style.json", OUT / f"{name}.style.json")
        gt = np.asarray(Image.open(DRAWINGS / f"{name}.hair.png")) > 127
        gh = np.asarray(Image.open(DRAWINGS / f"{name}.highlight.png")) > 127
        got = np.asarray(result.layers.coverage) > 0.5
        hl = np.asarray(result.layers.highlight) > 0.5
        summary[name] = {"template": result.report["template"], "seconds": round(result.report["seconds"], 1),
                         "gt_hair_iou": round(iou(got, gt), 4),
                         "gt_silhouette_chamfer_px": round(silhouette_chamfer(got, gt), 3),
                         "gt_highlight_iou": round(iou(hl, gh), 4),
                         "outline_chamfer_px": round(result.report["outline_chamfer_px"], 3)}
        layout, hair, shading = build(result.style, settle=False)
        views = []
        for yaw in (-30.0, 0.0, 30.0):
            cam = head_camera(256, 256, head_center=result.style.head_center,
                              head_radius=result.style.head_radius, yaw_deg=yaw)
            comp = np.asarray(Renderer(layout, 256, 256)(hair, shading, cam, Sharpness.hard()).composite)
            a = comp[..., 3:]
            views.append(comp[..., :3] * a + (1 - a))
        save_png(OUT / f"{name}.turn.png", np.concatenate(views, axis=1))
        print(name, summary[name])
    (OUT / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")


if __name__ == "__main__":
    main()
