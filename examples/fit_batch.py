"""Fit a folder of drawings from Python with ``diffhair.fit.fit_many`` (the engine of
``diffhair fit-batch``; docs/batch.md). Prints one line per drawing and writes OUT/NAME/.

    python examples/fit_batch.py [FOLDER] [--out out/batch] [--template NAME] [--steps N] [--size PX]
                                 [--workers N]

FOLDER defaults to docs/drawings (its drawings, not their masks or line-art versions); the bundled
drawings are given their head boxes through a manifest, other folders are fitted as they are.
"""

import argparse
import csv
import tempfile
from pathlib import Path

from diffhair.fit import BatchOptions, fit_many
from diffhair.fit.manifest import read_manifest

ROOT = Path(__file__).resolve().parents[1]
#: Head boxes of the bundled drawings; other drawings have their face found.
BOXES = {"bob": (151, 145, 361, 355), "long": (161, 120, 351, 310), "swept": (150, 140, 330, 320)}

def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("folder", nargs="?", type=Path, default=ROOT / "docs" / "drawings")
    parser.add_argument("--out", type=Path, default=ROOT / "out" / "batch")
    parser.add_argument("--template", default=BatchOptions.template,
                        help="start every fit from this template (default: the one that fits best)")
    parser.add_argument("--steps", type=int, default=BatchOptions.steps)
    parser.add_argument("--size", type=int, default=BatchOptions.size, help="working size, px")
    parser.add_argument("--workers", type=int, default=1)
    args = parser.parse_args()

    options = BatchOptions(template=args.template, steps=args.steps, size=args.size)
    with tempfile.TemporaryDirectory() as tmp:
        # A manifest of the folder's drawings, with the head boxes known for them.
        manifest = Path(tmp) / "drawings.csv"
        with open(manifest, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["path", "head_box"])
            for job in read_manifest(args.folder):
                box = BOXES.get(Path(job.path).stem)
                w.writerow([job.path, ",".join(map(str, box)) if box else ""])
        for row in fit_many(manifest, args.out, options, workers=args.workers, log=lambda *_: None):
            name = Path(row["path"]).name
            if row["status"] == "done":
                print(f"{name}: {row['template']}, hair IoU {row['hair_iou']:.3f}, {row['seconds']:.0f} s")
            else:
                print(f"{name}: {row['status']} ({row['error']})")


# The guard is needed: fit_many's workers are spawned processes, which import this script again.
if __name__ == "__main__":
    main()
