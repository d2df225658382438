"""Rasterize the example drawings and their ground-truth masks from the SVG sources in ``src/``.

The drawings are the project's own (MIT licence), drawn as SVG by hand and rasterized by
cairosvg, not by diffhair, so fitting them tests the fitter on pictures its renderer did not
make. For every ``src/NAME.svg`` this writes ``NAME.png`` (or ``NAME.jpg`` where the SVG asks
for it), and the ground-truth masks ``NAME.hair.png`` (visible hair, highlights included) and
``NAME.highlight.png``, and a line-art version ``NAME.lines.png`` (strokes only), rendered from the same source with every shape flat black or white and
no strokes. Run: ``pip install cairosvg && python docs/drawings/make_drawings.py``.
"""

from __future__ import annotations

import io
import xml.etree.ElementTree as ET
from pathlib import Path

import cairosvg
import numpy as np
from PIL import Image

HERE = Path(__file__).resolve().parent
SVG = "{http://www.w3.org/2000/svg}"
SHAPES = {f"{SVG}{k}" for k in ("path", "circle", "rect", "ellipse", "polygon")}
#: Drawings saved as JPEG (the rest as PNG): the off-centre, non-square one.
JPEG = {"swept": 88}


def rasterize(svg: bytes) -> np.ndarray:
    png = cairosvg.svg2png(bytestring=svg)
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))


def line_art(root: ET.Element) -> bytes:
    """The drawing's strokes only, black on white: what a line-art sketch of it would be."""
    root = ET.fromstring(ET.tostring(root))
    for el in root.iter():
        if el.tag in SHAPES or el.tag == f"{SVG}g":
            if el.get("stroke") not in (None, "none"):
                el.set("stroke", "#000000")
            if el.tag in SHAPES:
                el.set("fill", "#ffffff")
    return ET.tostring(root)


def flat(root: ET.Element, black: set[str]) -> bytes:
    """The drawing with shapes of the ``black`` classes black, every other shape white, no strokes."""
    root = ET.fromstring(ET.tostring(root))

    def walk(el: ET.Element, cls: str) -> None:
        cls = el.get("class", cls)
        for k in ("stroke", "stroke-width"):
            el.attrib.pop(k, None)
        if el.tag in SHAPES:
            el.set("fill", "#000000" if cls in black else "#ffffff")
            el.set("stroke", "none")
        for child in el:
            walk(child, cls)

    walk(root, "")
    return ET.tostring(root)


def main() -> None:
    ET.register_namespace("", SVG[1:-1])
    for src in sorted((HERE / "src").glob("*.svg")):
        name = src.stem
        root = ET.parse(src).getroot()
        image = Image.fromarray(rasterize(ET.tostring(root)))
        if name in JPEG:
            image.save(HERE / f"{name}.jpg", quality=JPEG[name])
        else:
            image.save(HERE / f"{name}.png")
        Image.fromarray(rasterize(line_art(root))).convert("L").save(HERE / f"{name}.lines.png")
        for mask, classes in (("hair", {"hair", "highlight"}), ("highlight", {"highlight"})):
            m = rasterize(flat(root, classes))[..., 0] < 128
            Image.fromarray((m * 255).astype(np.uint8)).save(HERE / f"{name}.{mask}.png")
        print(f"{name}: {image.size[0]}x{image.size[1]}")


if __name__ == "__main__":
    main()
