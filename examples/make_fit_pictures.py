"""Fit the three example drawings and write the pictures the README and docs/fitting.md show:
docs/images/fits/NAME.compare.png (drawing | fit | overlay, from the fit's own compare.png),
NAME.turn.png (the fit at -30, 0 and +30 degrees of yaw, drawn by the real-time GL renderer: the
look ``diffhair view`` shows, and no JAX compile for each style's sizes) and
docs/images/fits/summary.json (the scores against the SVG ground truth).

    python examples/make_fit_pictures.py [--fits DIR] [--out docs/images/fits]

With ``--fits`` the pictures are made from fits already in DIR/bob, DIR/long and DIR/swept (the
folders ``diffhair fit`` writes) instead of fitting again.
"""

import argparse
import json
import shutil
from pathlib import Path

import numpy as np
from PIL import Image

from diffhair import build, head_camera
from diffhair.fit import FitOptions, fit
from diffhair.fit.metrics import iou, silhouette_chamfer
from diffhair.gl import GLRenderer
from diffhair.io import save_png
from diffhair.style import load_style

ROOT = Path(__file__).resolve().parents[1]
DRAWINGS = ROOT / "docs" / "drawings"
EXAMPLES = {"bob": ("bob.png", (151, 145, 361, 355)), "long": ("long.png", (161, 120, 351, 310)),
            "swept": ("swept.jpg", (150, 140, 330, 320))}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--fits", type=Path, help="folders of fits already made, one per drawing")
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "images" / "fits")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    summary = {}
    for name, (file, box) in EXAMPLES.items():
        work = (args.fits or ROOT / "out" / "fits") / name
        if not args.fits:
            fit(DRAWINGS / file, work, FitOptions(head_box=box), progress=False)
        report = json.loads((work / "report.json").read_text())
        style = load_style(work / "style.json")
        shutil.copy(work / "compare.png", args.out / f"{name}.compare.png")
        shutil.copy(work / "style.json", args.out / f"{name}.style.json")
        gt, gh = _mask(DRAWINGS / f"{name}.hair.png"), _mask(DRAWINGS / f"{name}.highlight.png")
        got, hl = _mask(work / "hair.png"), _mask(work / "highlight.png")
        summary[name] = {"template": report["template"], "seconds": round(report["seconds"], 1),
                         "gt_hair_iou": round(iou(got, gt), 4),
                         "gt_silhouette_chamfer_px": round(silhouette_chamfer(got, gt), 3),
                         "gt_highlight_iou": round(iou(hl, gh), 4),
                         "outline_chamfer_px": round(report["outline_chamfer_px"], 3)}
        layout, hair, shading = build(style, settle=False)
        renderer = GLRenderer(layout, 256, 256)
        views = []
        for yaw in (-30.0, 0.0, 30.0):
            cam = head_camera(256, 256, head_center=style.head_center, head_radius=style.head_radius, yaw_deg=yaw)
            comp = renderer.render(hair, shading, cam).composite
            a = comp[..., 3:]
            views.append(comp[..., :3] * a + (1 - a))
        renderer.release()
        save_png(args.out / f"{name}.turn.png", np.concatenate(views, axis=1))
        print(name, summary[name])
    (args.out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")


def _mask(path: Path) -> np.ndarray:
    """A mask image (L), or the alpha of a fit's RGBA layer, as booleans."""
    with Image.open(path) as im:
        a = np.asarray(im)
    return (a[..., 3] if a.ndim == 3 else a) > 127


if __name__ == "__main__":
    main()
