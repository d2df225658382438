"""Measure ``segment`` and ``find_face`` on generated drawings with ground truth.

    python -m diffhair.fit.segment_eval 2000 2060 --kind color --sheet worst.png

prints, per seed, the hair IoU with the true face box, the face box found without one (IoU with
the true box) and the hair IoU from that found box (from the default framing where none is
found, as ``fit`` does), then means and minima; the sheet shows the
worst drawings first. Seeds below 1000 are for tuning; 1000 to 1059 were a first held-out range,
looked at once and since used to choose what to work on; 2000 and up are reported
(docs/fitting.md: 2000-2059, and 4000-4059 run once before and after the change of
2026-12-17), and a new range is due whenever one has been looked at to tune.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from diffhair.camera import default_head_box

from .drawings import KINDS, generate, mode_of
from .face import find_face
from .metrics import box_iou, iou
from .segment import segment


def evaluate(seed: int, kind: str, size: int = 512) -> dict:
    d = generate(seed, size, kind)
    kind = mode_of(kind)
    given = segment(d.rgb, d.face_box, kind)
    face = find_face(d.rgb, kind)
    row = {"seed": seed, "iou": iou(given.hair, d.hair), "confidence": given.confidence,
           "face_iou": box_iou(face.box, d.face_box) if face else 0.0,
           "traits": d.traits}
    box = face.box if face else default_head_box(d.rgb.shape[1], d.rgb.shape[0])
    row["iou_found_box"] = iou(segment(d.rgb, box, kind).hair, d.hair)
    half = lambda b: None if b is None else tuple(v / 2 for v in b)  # noqa: E731
    row["_sheet"] = (d.rgb[::2, ::2], given.hair[::2, ::2], d.hair[::2, ::2], half(face.box if face else None),
                     half(d.face_box))  # half size: a hundred rows stay small
    return row


def sheet(rows: list[dict], path: Path, columns: int = 6) -> None:
    """Worst first: each cell is the drawing with the found hair tinted, misses (true hair not
    found) in red and extras (found, not hair) in blue, the true face box in green and the found
    one in yellow."""
    from diffhair.io import save_png

    from .report import box_outline

    cells = []
    for r in sorted(rows, key=lambda r: r["iou"]):
        rgb, found, truth, fbox, tbox = r["_sheet"]
        img = 0.6 * rgb + 0.4
        img[found & truth] = 0.5 * img[found & truth] + 0.5 * np.array([0.2, 0.8, 0.3])
        img[truth & ~found] = (0.95, 0.1, 0.1)
        img[found & ~truth] = (0.1, 0.3, 0.95)
        for box, col in ((tbox, (0.0, 0.7, 0.0)), (fbox, (0.95, 0.8, 0.0))):
            if box is not None:
                frame = box_outline(img.shape, box)
                img[frame | np.roll(frame, 1, 0) | np.roll(frame, 1, 1)] = col
        cells.append(img)
    h, w = cells[0].shape[:2]
    rows_n = -(-len(cells) // columns)
    out = np.ones((rows_n * (h + 4), columns * (w + 4), 3))
    for k, c in enumerate(cells):
        y, x = divmod(k, columns)
        out[y * (h + 4):y * (h + 4) + h, x * (w + 4):x * (w + 4) + w] = c
    save_png(path, out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m diffhair.fit.segment_eval", description=__doc__.split("\n\n")[0])
    ap.add_argument("first", type=int)
    ap.add_argument("stop", type=int, help="one past the last seed")
    ap.add_argument("--kind", choices=KINDS, default="color", help="flat: the docs/drawings kind")
    ap.add_argument("--sheet", type=Path, help="contact sheet PNG, worst first")
    ap.add_argument("--json", type=Path, help="the per-seed rows as JSON")
    ap.add_argument("-q", "--quiet", action="store_true", help="only the summary")
    a = ap.parse_args(argv)
    rows = []
    for seed in range(a.first, a.stop):
        r = evaluate(seed, a.kind)
        rows.append(r)
        if not a.quiet:
            t = r["traits"]
            print(f"{seed:5d}  hair IoU {r['iou']:.3f}  face box IoU {r['face_iou']:.2f}  "
                  f"(found box: hair IoU {r['iou_found_box']:.3f})  conf {r['confidence']:.2f}  "
                  f"{t.get('style')} {t.get('hair')} {t.get('shading', '')}", flush=True)
    ious = np.array([r["iou"] for r in rows])
    faces = np.array([r["face_iou"] for r in rows])
    found = np.array([r["iou_found_box"] for r in rows])
    print(f"{a.kind} seeds {a.first}-{a.stop - 1}: hair IoU mean {ious.mean():.3f} min {ious.min():.3f} "
          f"({(ious < 0.75).sum()} below 0.75); face box IoU mean {faces.mean():.3f} min {faces.min():.3f} "
          f"({(faces < 0.6).sum()} below 0.6); hair IoU from the found box (else the default) mean {found.mean():.3f} "
          f"({(found < 0.75).sum()} below 0.75)")
    if a.sheet:
        sheet(rows, a.sheet)
    if a.json:
        a.json.write_text(json.dumps([{k: v for k, v in r.items() if k != "_sheet"} for r in rows], indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
