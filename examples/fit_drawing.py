"""Fit a hairstyle to one drawing from Python and look at the result.

    python examples/fit_drawing.py [DRAWING] [--head-box X0,Y0,X1,Y1]

Without arguments it fits docs/drawings/swept.jpg (off-centre, 640 x 480) into out/swept/.
"""

import argparse
from pathlib import Path

from diffhair.fit import FitOptions, fit

ROOT = Path(__file__).resolve().parents[1]

p = argparse.ArgumentParser()
p.add_argument("drawing", nargs="?", default=str(ROOT / "docs" / "drawings" / "swept.jpg"))
p.add_argument("--head-box", default="150,140,330,320")
p.add_argument("--out", default="out/swept")
args = p.parse_args()

box = tuple(float(v) for v in args.head_box.split(","))
result = fit(args.drawing, args.out, FitOptions(head_box=box))
r = result.report
print(f"template {r['template']}: hair IoU {r['hair_iou']:.3f}, silhouette {r['silhouette_chamfer_px']:.2f} px, "
      f"highlight IoU {r['highlight_iou']:.3f}, {r['seconds']:.0f} s")
print(f"light {result.style.shading.light_direction}, highlight threshold {result.style.shading.specular.threshold:.3f}")
