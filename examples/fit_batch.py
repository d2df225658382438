"""Fit a folder of drawings one after another; the compiled steps are shared, so every fit after
the first one of a size is faster. Prints one line per drawing and writes OUT/NAME/.

    python examples/fit_batch.py [FOLDER] [--out out/batch] [--template NAME] [--steps N] [--size PX]

FOLDER defaults to docs/drawings (colour drawings only); the other options are those of
``diffhair fit``, for every drawing.
"""

import argparse
from pathlib import Path

from diffhair.errors import DiffhairError
from diffhair.fit import FitOptions, fit
from diffhair.runtime import release_compiled_near_map_limit

ROOT = Path(__file__).resolve().parents[1]
#: Head boxes of the bundled drawings; other drawings use the default framing.
BOXES = {"bob": (151, 145, 361, 355), "long": (161, 120, 351, 310), "swept": (150, 140, 330, 320)}

parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
parser.add_argument("folder", nargs="?", type=Path, default=ROOT / "docs" / "drawings")
parser.add_argument("--out", type=Path, default=ROOT / "out" / "batch")
parser.add_argument("--template", default=FitOptions.template,
                    help="start every fit from this template (default: the one that fits best)")
parser.add_argument("--steps", type=int, default=FitOptions.steps)
parser.add_argument("--size", type=int, default=FitOptions.size, help="working size, px")
args = parser.parse_args()

for path in sorted(args.folder.iterdir()):
    if path.suffix.lower() not in (".png", ".jpg", ".jpeg", ".webp") or path.stem.count(".") > 0:
        continue  # masks and line-art versions are named NAME.kind.png
    options = FitOptions(head_box=BOXES.get(path.stem), template=args.template, steps=args.steps, size=args.size)
    try:
        r = fit(path, args.out / path.stem, options, progress=False, log=lambda *_: None).report
    except DiffhairError as e:
        print(f"{path.name}: skipped ({e})")
        continue
    print(f"{path.name}: {r['template']}, hair IoU {r['hair_iou']:.3f}, {r['seconds']:.0f} s")
    release_compiled_near_map_limit()  # each fit compiles hundreds of programs: see diffhair.runtime
