"""A fit's outputs (SPEC 5): the style, the layers as PNGs, the comparison sheet, the loss plot
and the JSON report; every file written atomically.

They are one set: ``report.json`` is written last, once the others are in place, and a stop
asked for while they are written waits until it is (:func:`diffhair.stop.deferred`). A fit that
writes its progress into a folder first removes an earlier fit's set, report first
(:func:`clear_outputs`). So a folder with a ``report.json`` holds one fit's complete outputs, and
one without it at most a checkpoint and the style it holds.
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np

from diffhair import stop
from diffhair.io import atomic_write_bytes, save_png
from diffhair.style import Style, save_style

from .metrics import boundary
from .source import save_mask


def compare_sheet(target_rgb: np.ndarray, composite: np.ndarray, coverage: np.ndarray, hair_mask: np.ndarray,
                  background) -> np.ndarray:
    """target | render (over the drawing's background colour) | overlay: the drawing faded, the
    drawing's hair boundary in cyan and the render's in magenta."""
    bg = np.asarray(background, dtype=np.float64).reshape(1, 1, 3)
    a = composite[..., 3:]
    render = composite[..., :3] * a + bg * (1.0 - a)
    overlay = 0.55 + 0.45 * target_rgb
    grow = lambda m: m | np.roll(m, 1, 0) | np.roll(m, 1, 1)  # noqa: E731
    overlay[grow(boundary(hair_mask))] = (0.0, 0.75, 0.9)
    overlay[grow(boundary(coverage > 0.5))] = (0.9, 0.0, 0.6)
    gap = np.ones((target_rgb.shape[0], 8, 3))
    return np.concatenate([target_rgb, gap, render, gap, overlay], axis=1)


def box_outline(shape, box) -> np.ndarray:
    """The one-pixel outline of a box (x0, y0, x1, y1) clipped to an image of ``shape``."""
    h, w = shape[:2]
    x0, y0, x1, y1 = (int(round(v)) for v in box)
    x0, x1 = int(np.clip(x0, 0, w - 1)), int(np.clip(x1, 0, w - 1))
    y0, y1 = int(np.clip(y0, 0, h - 1)), int(np.clip(y1, 0, h - 1))
    frame = np.zeros((h, w), bool)
    frame[y0:y1 + 1, [x0, x1]] = frame[[y0, y1], x0:x1 + 1] = True
    return frame


def segment_sheet(rgb: np.ndarray, hair: np.ndarray, head_box) -> np.ndarray:
    """drawing | the hair tinted and outlined over the faded drawing, the face box in green |
    the mask: enough to see at a glance what was taken for hair."""
    overlay = 0.5 + 0.5 * rgb
    overlay[hair] = 0.55 * overlay[hair] + 0.45 * np.array([1.0, 0.2, 0.6])
    grow = lambda m: m | np.roll(m, 1, 0) | np.roll(m, 1, 1)  # noqa: E731
    overlay[grow(boundary(hair))] = (0.9, 0.0, 0.5)
    overlay[grow(box_outline(hair.shape, head_box))] = (0.0, 0.7, 0.2)
    gap = np.ones((hair.shape[0], 8, 3))
    return np.concatenate([rgb, gap, overlay, gap, np.repeat(hair[..., None].astype(float), 3, 2)], axis=1)


def contact_sheet(rows: list[tuple[list[np.ndarray], str]], cell: int = 192) -> np.ndarray:
    """One strip a row, top to bottom: its panels (RGB in [0, 1], any size) side by side, each
    scaled to ``cell`` pixels high, and its caption at the top left."""
    from PIL import Image, ImageDraw
    from skimage.transform import resize

    strips = []
    for panels, caption in rows:
        strip = np.concatenate([resize(p, (cell, max(1, round(cell * p.shape[1] / p.shape[0])), 3), order=1,
                                       anti_aliasing=True) for p in panels], axis=1)
        img = Image.fromarray(np.round(255 * np.clip(strip, 0, 1)).astype(np.uint8))
        ImageDraw.Draw(img).text((4, 4), caption, fill=(0, 0, 0))
        strips.append(np.asarray(img, np.float64) / 255.0)
    width = max(s.shape[1] for s in strips)
    strips = [np.pad(s, ((0, 0), (0, width - s.shape[1]), (0, 0)), constant_values=1.0) for s in strips]
    gap = np.ones((4, width, 3))
    return np.concatenate([x for s in strips for x in (s, gap)][:-1], axis=0)


def loss_plot(history: dict, path: Path) -> None:
    """Loss curves per term (log scale) against the step."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4), dpi=100)
    for name, values in history.items():
        v = np.asarray(values, dtype=np.float64)
        if len(v) and np.any(v > 0):
            ax.plot(np.maximum(v, 1e-8), label=name, lw=2.0 if name == "total" else 1.0)
    ax.set_yscale("log")
    ax.set_xlabel("step")
    ax.set_ylabel("loss (unweighted terms)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


#: A finished fit's outputs beside ``style.json`` (and ``checkpoint.npz``), the report first.
FINAL_OUTPUTS = ("report.json", "render.png", "hair.png", "outline.png", "highlight.png", "compare.png", "loss.png",
                 "hair_mask.png")


def clear_outputs(out: Path) -> None:
    """Remove an earlier fit's set of outputs from ``out`` (the report first: what is left
    without it is never taken for a finished fit)."""
    for name in FINAL_OUTPUTS:
        (out / name).unlink(missing_ok=True)


def write_outputs(out: Path, target, style: Style, layers, rep: dict, drawing_size=None) -> None:
    """Every output of a fit, the report last; ``hair_mask.png`` (what the fit took for hair) at
    ``drawing_size``, the drawing's own, so that it can be corrected and handed back with
    --hair-mask."""
    with stop.deferred():
        _write_outputs(out, target, style, layers, rep, drawing_size)


def _write_outputs(out: Path, target, style: Style, layers, rep: dict, drawing_size) -> None:
    save_mask(out / "hair_mask.png", target.hair, drawing_size)
    comp = np.asarray(layers.composite)
    cov = np.asarray(layers.coverage)
    save_style(style, out / "style.json")
    save_png(out / "render.png", comp)
    save_png(out / "hair.png", np.asarray(layers.hair))
    save_png(out / "outline.png", np.asarray(layers.outline))
    save_png(out / "highlight.png", np.asarray(layers.highlight))
    bg = target.palette["background"][0] if target.palette.get("background") else (1.0, 1.0, 1.0)
    save_png(out / "compare.png", compare_sheet(target.rgb, comp, cov, target.hair, bg))
    loss_plot(rep["loss_history"], out / "loss.png")
    atomic_write_bytes(out / "report.json", (json.dumps(rep, indent=2) + "\n").encode())
