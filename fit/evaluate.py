"""The generated-drawing benchmark (``diffhair eval``): fits of drawings made by
:mod:`diffhair.fit.drawings`, scored against the truth the generator knows.

Seed ranges: seeds below 1000 are for tuning and may be looked at freely. A report is made on a
range that no tuning has looked at (docs/fitting.md says which ranges have been used); once a
range has been looked at to choose what to change, it is a tuning range too.

Each drawing is fitted exactly as ``diffhair fit`` would (its own output folder under ``--out``),
given either the truth (the hair mask and the face box: this measures the fitting alone) or
nothing (the hair and the face found automatically: the whole product).
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from diffhair.errors import DiffhairError
from diffhair.runtime import peak_memory_mb, release_compiled_near_map_limit
from diffhair.templates import TEMPLATES

from . import report
from .drawings import KINDS, generate, mode_of, save
from .head import BODIES, HEADS
from .metrics import chamfer, iou, silhouette_chamfer
from .options import FitOptions
from .run import fit
from .source import save_mask

GIVEN = ("truth", "auto")
#: Side of the generated drawings, in pixels.
DRAWING_SIZE = 512


@dataclass(frozen=True)
class EvalOptions:
    count: int = 12
    seed: int = 4000  # first seed; the drawings are seed, seed + 1, ... (docs/fitting.md: which are used)
    kind: str = "color"  # color, lines, or flat (the docs/drawings kind, fitted in colour mode)
    given: str = "truth"  # truth: the true hair mask and face box; auto: both found
    steps: int = 150
    size: int = 256  # the fits' working resolution
    head: str = "face"  # fit --head
    body: str = "none"  # fit --body
    template: str = "auto"  # fit --template
    grow: bool = True  # fit --no-grow turns it off

    def check(self) -> None:
        if not 1 <= self.count <= 10_000:
            raise DiffhairError(f"--generated {self.count}: expected 1 to 10000 drawings")
        if not 0 <= self.seed < 2**31 - self.count:
            raise DiffhairError(f"--seed {self.seed}: expected 0 to {2**31 - 1 - self.count}")
        if self.kind not in KINDS:
            raise DiffhairError(f"--mode {self.kind}: expected one of {', '.join(KINDS)}")
        if self.given not in GIVEN:
            raise DiffhairError(f"--given {self.given}: expected one of {', '.join(GIVEN)}")
        if self.head not in HEADS:
            raise DiffhairError(f"--head {self.head}: expected one of {', '.join(HEADS)}")
        if self.body not in BODIES:
            raise DiffhairError(f"--body {self.body}: expected one of {', '.join(BODIES)}")
        if self.template != "auto" and self.template not in TEMPLATES:
            raise DiffhairError(f"--template {self.template}: expected auto or one of {', '.join(TEMPLATES)}")


def evaluate_one(seed: int, out: Path, options: EvalOptions) -> dict:
    """Generate drawing ``seed``, fit it into ``out``, and score the fit against the truth."""
    d = generate(seed, DRAWING_SIZE, options.kind)
    out.mkdir(parents=True, exist_ok=True)
    save(d, out / "drawing.png")
    mask = None
    if options.given == "truth":
        mask = out / "true_hair.png"
        save_mask(mask, d.hair, d.hair.shape[::-1])
    fit_options = FitOptions(mode=mode_of(options.kind), head_box=d.face_box if options.given == "truth" else None,
                             hair_mask=str(mask) if mask else None, steps=options.steps, size=options.size,
                             head=options.head, body=options.body, template=options.template, grow=options.grow)
    row = {"seed": seed, "kind": options.kind, "given": options.given, "traits": d.traits}
    t = time.perf_counter()
    try:
        result = fit(out / "drawing.png", out / "fit", fit_options, progress=False, log=lambda *_: None)
    except DiffhairError as e:  # the drawing defeats the fit (no hair found, ...): scored as a miss
        row.update(status="failed", error=str(e), hair_iou=0.0, silhouette_chamfer_px=math.inf,
                   outline_chamfer_px=math.inf, seconds=time.perf_counter() - t, template=None)
        row["_sheet"] = (d.rgb, np.zeros_like(d.hair), d.hair, np.ones_like(d.rgb))
        return row
    hair = np.asarray(result.layers.coverage) > 0.5
    ink = np.asarray(result.layers.outline) > 0.5
    row.update(status="done", error="", hair_iou=iou(hair, d.hair), silhouette_chamfer_px=silhouette_chamfer(hair, d.hair),
               # no lines drawn (a colour drawing without ink): nothing to follow
               outline_chamfer_px=chamfer(ink & hair, d.hair_lines) if d.hair_lines.any() else math.nan,
               seconds=time.perf_counter() - t, template=result.report["template"])
    comp = np.asarray(result.layers.composite, np.float64)
    render = comp[..., :3] * comp[..., 3:4] + (1.0 - comp[..., 3:4])  # over white
    row["_sheet"] = (d.rgb, hair, d.hair, render)
    return row


def summarise(rows: list[dict]) -> dict:
    """Means and worsts over the drawings (failed fits count as IoU 0)."""
    ious = np.array([r["hair_iou"] for r in rows])
    sil = np.array([r["silhouette_chamfer_px"] for r in rows])
    out = np.array([r["outline_chamfer_px"] for r in rows])
    secs = np.array([r["seconds"] for r in rows])
    finite = lambda a: a[np.isfinite(a)]  # noqa: E731
    return {
        "drawings": len(rows), "failed": sum(r["status"] != "done" for r in rows),
        "hair_iou_mean": float(ious.mean()), "hair_iou_median": float(np.median(ious)),
        "hair_iou_worst": float(ious.min()), "below_0.75": int((ious < 0.75).sum()),
        "silhouette_chamfer_mean_px": float(finite(sil).mean()) if finite(sil).size else math.nan,
        "silhouette_chamfer_worst_px": float(sil.max()),
        "outline_chamfer_mean_px": float(finite(out).mean()) if finite(out).size else math.nan,
        "seconds_mean": float(secs.mean()), "seconds_max": float(secs.max()),
    }


def table(rows: list[dict], summary: dict, options: EvalOptions) -> str:
    """The per-drawing table (worst first) and the summary, as Markdown."""
    lines = [f"# diffhair eval: {options.count} generated {options.kind} drawings from seed {options.seed}, "
             f"given {options.given}, head {options.head}, {options.steps} steps at {options.size} px", "",
             "| seed | hair IoU | silhouette chamfer px | outline chamfer px | s | template | style | hair | status |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in sorted(rows, key=lambda r: r["hair_iou"]):
        t = r["traits"]
        lines.append(f"| {r['seed']} | {r['hair_iou']:.3f} | {r['silhouette_chamfer_px']:.2f} | "
                     f"{r['outline_chamfer_px']:.2f} | {r['seconds']:.0f} | {r['template']} | {t.get('style')} | "
                     f"{t.get('hair')} {t.get('shading', '')} | {r['status']} {r['error']} |")
    s = summary
    lines += ["", f"hair IoU mean {s['hair_iou_mean']:.3f}, median {s['hair_iou_median']:.3f}, worst "
                  f"{s['hair_iou_worst']:.3f} ({s['below_0.75']} below 0.75, {s['failed']} failed); silhouette "
                  f"chamfer mean {s['silhouette_chamfer_mean_px']:.2f} px, worst {s['silhouette_chamfer_worst_px']:.2f}; "
                  f"outline chamfer mean {s['outline_chamfer_mean_px']:.2f} px; {s['seconds_mean']:.0f} s a fit "
                  f"(longest {s['seconds_max']:.0f})"]
    return "\n".join(lines) + "\n"


def contact_sheet(rows: list[dict], cell: int = 192) -> np.ndarray:
    """Worst fit first, one row a drawing: the drawing, the fitted render, and the hair masks
    (green both, red drawn but not fitted, blue fitted but not drawn), captioned."""
    strips = []
    for r in sorted(rows, key=lambda r: r["hair_iou"]):
        rgb, fitted, truth, render = r["_sheet"]
        over = 0.5 * rgb + 0.5
        over[fitted & truth] = (0.3, 0.75, 0.35)
        over[truth & ~fitted] = (0.95, 0.15, 0.1)
        over[fitted & ~truth] = (0.15, 0.3, 0.95)
        strips.append(([rgb, render, over], f"seed {r['seed']}  IoU {r['hair_iou']:.3f}  {r['status']}"))
    return report.contact_sheet(strips, cell)


def run_eval(options: EvalOptions, out: Path, progress: bool | None = None, log=print) -> dict:
    """Fit every drawing, write ``summary.md``, ``summary.json`` and ``sheet.png`` (worst first)
    into ``out``, and return the summary."""
    import sys

    from tqdm import tqdm

    from diffhair.io import save_png

    options.check()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    seeds = range(options.seed, options.seed + options.count)
    bar = tqdm(seeds, disable=not (sys.stderr.isatty() if progress is None else progress), unit="drawing",
               dynamic_ncols=True)
    for seed in bar:
        row = evaluate_one(seed, out / f"{options.kind}-{seed}", options)
        rows.append(row)
        release_compiled_near_map_limit()  # a long evaluation compiles thousands of programs
        bar.set_postfix(iou=f"{row['hair_iou']:.3f}", worst=f"{min(r['hair_iou'] for r in rows):.3f}")
    bar.close()
    summary = summarise(rows)
    summary["peak_rss_mb"] = round(peak_memory_mb())
    summary["options"] = vars(options)
    (out / "summary.md").write_text(table(rows, summary, options))
    (out / "summary.json").write_text(json.dumps({"summary": summary, "drawings": [
        {k: v for k, v in r.items() if k != "_sheet"} for r in rows]}, indent=1))
    save_png(out / "sheet.png", contact_sheet(rows))
    log(table(rows, summary, options).strip().splitlines()[-1])
    log(f"wrote {out / 'summary.md'}, {out / 'summary.json'} and {out / 'sheet.png'} (worst first)")
    return summary
