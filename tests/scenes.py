"""Small hand-made scenes for the tests (geometry chosen so the expected answers are known)."""

from __future__ import annotations

import numpy as np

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
