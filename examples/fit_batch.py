"""Fit a folder of drawings one after another; the compiled steps are shared, so every fit after
the first one of a size is faster. Prints one line per drawing and writes out/batch/NAME/.

    python examples/fit_batch.py [FOLDER]   (default: docs/drawings, colour drawings only)
"""

import sys
from pathlib import Path

from diffhair.errors import DiffhairError
from diffhair.fit import FitOptions, fit

ROOT = Path(__file__).resolve().parents[1]
folder = Path(sys.argv[1]) if len(sys.argv) > 1 else ROOT / "docs" / "drawings"
#: Head boxes of the bundled drawings; other drawings use the default framing.
BOXES = {"bob": (151, 145, 361, 355), "long": (161, 120, 351, 310), "swept": (150, 140, 330, 320)}

for path in sorted(folder.iterdir()):
    if path.suffix.lower() not in (".png", ".jpg", ".jpeg", ".webp") or path.stem.count(".") > 0:
        continue  # masks and line-art versions are named NAME.kind.png
    try:
        r = fit(path, ROOT / "out" / "batch" / path.stem, FitOptions(head_box=BOXES.get(path.stem)),
                progress=False, log=lambda *_: None).report
    except DiffhairError as e:
        print(f"{path.name}: skipped ({e})")
        continue
    print(f"{path.name}: {r['template']}, hair IoU {r['hair_iou']:.3f}, {r['seconds']:.0f} s")
