"""Two runs of ``diffhair eval`` on the same seeds, side by side: a Markdown table of each drawing's
hair IoU and silhouette chamfer in both (worst of the second first), their means, and a contact
sheet (the drawing | the first run's fit | the second run's fit, worst of the second first).

    diffhair eval --generated 12 --seed 4000 --out before/ --no-grow
    diffhair eval --generated 12 --seed 4000 --out after/
    python examples/compare_evals.py before/ after/ --out sheet.png [--worst 6]
"""

import argparse
import json
from pathlib import Path

import numpy as np
from PIL import Image

from diffhair.fit.report import contact_sheet
from diffhair.io import save_png


def _rows(folder: Path) -> dict[int, dict]:
    data = json.loads((folder / "summary.json").read_text())
    return {r["seed"]: r for r in data["drawings"]}


def _picture(path: Path) -> np.ndarray:
    """An RGB picture in [0, 1], a transparent one over white; grey where a failed fit left none."""
    if not path.exists():
        return np.full((64, 64, 3), 0.8)
    with Image.open(path) as im:
        a = np.asarray(im.convert("RGBA"), np.float64) / 255.0
    return a[..., :3] * a[..., 3:] + (1.0 - a[..., 3:])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("before", type=Path)
    ap.add_argument("after", type=Path)
    ap.add_argument("--out", type=Path, help="the contact sheet (PNG)")
    ap.add_argument("--worst", type=int, help="only the N worst of the second run on the sheet")
    args = ap.parse_args()
    a, b = _rows(args.before), _rows(args.after)
    seeds = sorted(set(a) & set(b), key=lambda s: b[s]["hair_iou"])
    if not seeds:
        raise SystemExit(f"{args.before} and {args.after} share no seeds")
    print("| seed | style | template | hair IoU | silhouette chamfer px |")
    print("|---|---|---|---|---|")
    for s in seeds:
        ra, rb = a[s], b[s]
        print(f"| {s} | {rb['traits'].get('style')} | {ra['template']} -> {rb['template']} | "
              f"{ra['hair_iou']:.3f} -> {rb['hair_iou']:.3f} | "
              f"{ra['silhouette_chamfer_px']:.2f} -> {rb['silhouette_chamfer_px']:.2f} |")
    for name, rows in ((args.before, a), (args.after, b)):
        iou = np.array([rows[s]["hair_iou"] for s in seeds])
        sil = np.array([rows[s]["silhouette_chamfer_px"] for s in seeds])
        secs = np.array([rows[s]["seconds"] for s in seeds])
        print(f"{name}: hair IoU mean {iou.mean():.3f}, median {np.median(iou):.3f}, worst {iou.min():.3f}, "
              f"{int((iou < 0.75).sum())} below 0.75; silhouette chamfer mean {np.mean(sil[np.isfinite(sil)]):.2f} px, "
              f"worst {sil.max():.2f}; {secs.mean():.0f} s a fit")
    if args.out:
        strips = []
        for s in seeds[: args.worst or len(seeds)]:
            ra, rb = a[s], b[s]
            kind = rb["kind"]
            panels = [_picture(args.after / f"{kind}-{s}" / "drawing.png"),
                      _picture(args.before / f"{kind}-{s}" / "fit" / "render.png"),
                      _picture(args.after / f"{kind}-{s}" / "fit" / "render.png")]
            strips.append((panels, f"seed {s}  IoU {ra['hair_iou']:.3f} -> {rb['hair_iou']:.3f}"))
        save_png(args.out, contact_sheet(strips))
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
