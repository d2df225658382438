"""Small hand-made scenes for the tests (geometry chosen so the expected answers are known)."""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import numpy as np
from PIL import Image

from diffhair.style import Specular, Shading, Strand, Style


def straight_strand(x: float, z: float, top: float = 0.9, bottom: float = -0.3, n: int = 5) -> np.ndarray:
    """A strand hanging straight down in front of the head at (x, z)."""
    y = np.linspace(top, bottom, n)
    return np.stack([np.full(n, x), y, np.full(n, z)], axis=1)


def curtain(xs=(-0.35, 0.0, 0.35), z: float = 1.25, width: float = 0.4, levels=(1, 1, 1),
            particles: int = 120, **spec) -> Style:
    """Parallel strands hanging in front of the face: neighbours left to right."""
    strands = [Strand(straight_strand(x, z), width, lv) for x, lv in zip(xs, levels)]
    shading = Shading(light_direction=(0.0, 0.3, 1.0), specular=Specular(**spec) if spec else Specular())
    return Style(name="curtain", strands=strands, particles=particles, shading=shading)


DRAWINGS = Path(__file__).resolve().parents[1] / "docs" / "drawings"


class Drawing(NamedTuple):
    path: Path
    hair: Path  # its hair mask
    box: tuple[int, int, int, int]  # its face box

    @property
    def box_arg(self) -> str:
        return ",".join(map(str, self.box))


def half_bob(folder: Path) -> Drawing:
    """The bob example drawing and its hair mask at half their size (256 x 256), written to
    ``folder``: the drawing of the tests whose fits show behaviour (stops, resumes, batches), not
    quality. A fit's steps after Adam (the trim, the shading's choice, the final render) work at
    the drawing's size, so there they take about a quarter of the time they take at 512."""
    folder.mkdir(parents=True, exist_ok=True)
    with Image.open(DRAWINGS / "bob.png") as im:
        im.convert("RGB").resize((256, 256), Image.LANCZOS).save(folder / "bob.png")
    with Image.open(DRAWINGS / "bob.hair.png") as im:
        hair = np.asarray(im.convert("L").resize((256, 256), Image.BOX)) >= 128
    Image.fromarray((hair * 255).astype(np.uint8)).save(folder / "bob.hair.png")
    return Drawing(folder / "bob.png", folder / "bob.hair.png", (75, 72, 180, 177))  # bob's (151, 145, 361, 355)
