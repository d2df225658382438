"""A batch's summary (``diffhair fit-batch``): ``summary.csv`` in manifest order, and
``summary.png`` and ``index.html`` with the worst fits first (failed drawings, then by hair IoU)."""

from __future__ import annotations

import csv
import html
import io
import math
from pathlib import Path

import numpy as np

from diffhair.io import atomic_write_bytes, save_png

from .batch import COLUMNS, summary_key
from .report import contact_sheet

#: Decimals summary.csv gives each number.
DECIMALS = {"hair_iou": 6, "silhouette_chamfer_px": 6, "outline_chamfer_px": 6, "seconds": 2, "compile_s": 2,
            "peak_memory_mb": 1}


def write_summary(out: Path, rows: list[dict]) -> None:
    atomic_write_bytes(out / "summary.csv", summary_csv(rows).encode())
    worst_first = sorted(rows, key=summary_key)
    save_png(out / "summary.png", summary_sheet(out, worst_first))
    atomic_write_bytes(out / "index.html", summary_html(worst_first).encode())


def cell(row: dict, column: str) -> str:
    v = row.get(column, "")
    if isinstance(v, float):
        return f"{v:.{DECIMALS.get(column, 6)}f}" if math.isfinite(v) else str(v)
    return str(v)


def summary_csv(rows: list[dict]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(COLUMNS)
    for r in rows:
        w.writerow([cell(r, c) for c in COLUMNS])
    return buf.getvalue()


def _caption(r: dict) -> str:
    if r["status"] == "done":
        return (f"{r['folder']}  IoU {r['hair_iou']:.3f}  chamfer {r['silhouette_chamfer_px']:.1f} px  "
                f"{r['template']}  {r['seconds']:.0f} s")
    return f"{r['folder']}  {r['status'].upper()}"


def summary_sheet(out: Path, worst_first: list[dict], height: int = 128) -> np.ndarray:
    """A strip a drawing: its fit's comparison sheet (drawing | render | outlines), or for one
    that did not finish the drawing where it can be read, beside a grey panel."""
    from PIL import Image

    strips = []
    for r in worst_first:
        panels = []
        for path in ([out / r["folder"] / "compare.png"] if r["status"] == "done" else [Path(r["path"])]):
            try:
                with Image.open(path) as im:
                    panels.append(np.asarray(im.convert("RGB"), np.float64) / 255.0)
            except Exception:  # noqa: BLE001 - a drawing that does not open is shown as a grey panel
                pass
        if r["status"] != "done":
            panels = panels[:1] + [_text_panel(r["error"] or r["status"], height)]
        strips.append((panels, _caption(r)))
    return contact_sheet(strips, height)


def _text_panel(text: str, height: int) -> np.ndarray:
    """A grey panel two cells wide with ``text`` wrapped on it."""
    import textwrap

    from PIL import Image, ImageDraw

    img = Image.new("RGB", (2 * height, height), (204, 204, 204))
    ImageDraw.Draw(img).multiline_text((4, 18), "\n".join(textwrap.wrap(text, 40)[:8]), fill=(90, 0, 0))
    return np.asarray(img, np.float64) / 255.0


def summary_html(worst_first: list[dict]) -> str:
    e = html.escape
    head = "".join(f"<th>{e(c)}</th>" for c in ("", "drawing", "status", "hair IoU", "silhouette chamfer px",
                                                 "outline chamfer px", "template", "s", "compile s", "peak MB",
                                                 "error"))
    body = []
    for r in worst_first:
        f = e(r["folder"])
        thumb = f'<a href="{f}/compare.png"><img src="{f}/compare.png" height="96"></a>' if r["status"] == "done" else ""
        links = (f' (<a href="{f}/report.json">report</a>, <a href="{f}/style.json">style</a>)'
                 if r["status"] == "done" else "")
        cells = [thumb, f'<a href="{f}/">{e(r["path"])}</a>{links}', e(r["status"])]
        cells += [e(cell(r, c)) for c in ("hair_iou", "silhouette_chamfer_px", "outline_chamfer_px", "template",
                                          "seconds", "compile_s", "peak_memory_mb", "error")]
        cls = "" if r["status"] == "done" else ' class="bad"'
        body.append(f"<tr{cls}>" + "".join(f"<td>{c}</td>" for c in cells) + "</tr>")
    done = sum(r["status"] == "done" for r in worst_first)
    return f"""<!doctype html>
<html><head><meta charset="utf-8"><title>diffhair fit-batch</title>
<style>body{{font-family:sans-serif}} table{{border-collapse:collapse}} td,th{{border:1px solid #ccc;padding:4px}}
tr.bad{{background:#fdd}}</style></head>
<body><h1>diffhair fit-batch: {done} of {len(worst_first)} drawings fitted</h1>
<p>Worst first: drawings that did not finish, then by hair IoU. Each drawing's folder holds what
<code>diffhair fit</code> writes.</p>
<table><tr>{head}</tr>
{chr(10).join(body)}
</table></body></html>
"""
