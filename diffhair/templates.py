"""Built-in hairstyles, grown procedurally: roots placed on the scalp, strands draped over the
head sphere by the spring-mass settle of :mod:`diffhair.physics`. Each template is made by code
here (no outside data), MIT-licensed with the project.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from .errors import DiffhairError
from .physics import drape, settle
from .style import Shading, Specular, Strand, Style, Tones

N_POINTS = 7  # control points per strand


@dataclass(frozen=True)
class Group:
    """A row of strands: roots along an arc of the scalp and how they hang."""

    azimuth: tuple[float, float]  # degrees from the face (+z) towards +x
    latitude: float  # degrees above the equator
    count: int
    length: float  # head radii
    width: float
    lift: float  # how much the root direction leans out from the scalp
    sweep: float = 0.0  # sideways lean of the root direction (+: towards +x)
    forward: float = 0.0  # lean towards the face
    stiffness: float = 0.5
    gravity: float = 1.0
    offset: float = 0.04  # clearance above the scalp, head radii
    jitter: float = 0.05  # random variation of length, fraction


def _scalp(az_deg, lat_deg):
    az, lat = np.radians(az_deg), np.radians(lat_deg)
    return np.stack([np.sin(az) * np.cos(lat), np.sin(lat) * np.ones_like(az), np.cos(az) * np.cos(lat)], axis=-1)


def _grow(groups: list[Group], rng: np.random.Generator) -> list[Strand]:
    strands: list[Strand] = []
    for g in groups:
        az = np.linspace(*g.azimuth, g.count) if g.count > 1 else np.array([np.mean(g.azimuth)])
        az = az + rng.uniform(-1.5, 1.5, g.count)
        lat = g.latitude + rng.uniform(-2.0, 2.0, g.count)
        out = _scalp(az, lat)
        roots = out * 1.0
        azr, latr = np.radians(az), np.radians(lat)
        south = np.stack([np.sin(azr) * np.sin(latr), -np.cos(latr), np.cos(azr) * np.sin(latr)], axis=-1)
        east = np.stack([np.cos(azr), np.zeros_like(azr), -np.sin(azr)], axis=-1)
        face = np.array([0.0, 0.0, 1.0])
        direction = south + g.lift * out + g.sweep * east + g.forward * face
        lengths = g.length * (1.0 + g.jitter * rng.uniform(-1, 1, g.count))
        pts = drape(roots, direction, lengths, N_POINTS, stiffness=g.stiffness, gravity=g.gravity,
                    center=np.zeros(3), radius=1.0 + g.offset)
        strands += [Strand(p, g.width, 1) for p in pts]
    return strands


def _finish(name: str, strands: list[Strand], shading: Shading, seed: int) -> Style:
    rng = np.random.default_rng(seed + 1)
    pts = np.stack([s.points for s in strands])
    pts = settle(pts, np.full(len(pts), N_POINTS), np.zeros(3), 1.0)
    levels = rng.integers(0, 3, len(strands))
    strands = [Strand(p, s.width, int(lv)) for p, s, lv in zip(pts, strands, levels)]
    return Style(name=name, strands=strands, particles=2000, seed=seed, shading=shading)


def _shading(dark, mid, light, *, threshold: float, weight=0.7, shininess=8.0) -> Shading:
    return Shading(hair_tones=Tones([-0.05, 0.55], [dark, mid, light]),
                   specular=Specular(weight=weight, shininess=shininess, threshold=threshold))


def bob(seed: int = 0) -> Style:
    """Chin-length bob with blunt straight bangs."""
    rng = np.random.default_rng(seed)
    groups = [
        Group((-52, 52), 52, 11, 0.95, 0.34, lift=0.35, forward=0.4, stiffness=0.35),
        Group((62, 118), 40, 5, 1.75, 0.42, lift=0.3, stiffness=0.35),
        Group((-118, -62), 40, 5, 1.75, 0.42, lift=0.3, stiffness=0.35),
        Group((128, 232), 30, 9, 1.8, 0.48, lift=0.3, stiffness=0.35),
        Group((140, 220), 62, 7, 1.9, 0.46, lift=0.3, stiffness=0.35, offset=0.08),
        Group((70, 290), 78, 8, 1.5, 0.44, lift=0.25, stiffness=0.35, offset=0.1),
        Group((-50, 50), 76, 4, 1.2, 0.42, lift=0.25, forward=0.3, stiffness=0.35, offset=0.1),
    ]
    return _finish("bob", _grow(groups, rng), _shading((0.28, 0.20, 0.40), (0.48, 0.36, 0.64), (0.64, 0.52, 0.80), threshold=0.58), seed)


def long(seed: int = 0) -> Style:
    """Long straight hair to the waist, bangs parted in the middle and swept aside."""
    rng = np.random.default_rng(seed)
    groups = [
        Group((4, 50), 54, 6, 1.25, 0.34, lift=0.3, sweep=0.55, forward=0.3, stiffness=0.3),
        Group((-50, -4), 54, 6, 1.25, 0.34, lift=0.3, sweep=-0.55, forward=0.3, stiffness=0.3),
        Group((62, 120), 38, 6, 3.2, 0.4, lift=0.25, stiffness=0.2),
        Group((-120, -62), 38, 6, 3.2, 0.4, lift=0.25, stiffness=0.2),
        Group((128, 232), 28, 10, 3.4, 0.46, lift=0.25, stiffness=0.2),
        Group((135, 225), 60, 7, 3.4, 0.44, lift=0.25, stiffness=0.2, offset=0.08),
        Group((70, 290), 78, 8, 3.0, 0.42, lift=0.2, stiffness=0.2, offset=0.1),
        Group((-50, 50), 76, 4, 1.5, 0.42, lift=0.25, forward=0.2, stiffness=0.3, offset=0.1),
    ]
    return _finish("long", _grow(groups, rng), _shading((0.10, 0.12, 0.22), (0.20, 0.24, 0.42), (0.32, 0.38, 0.60),
                                                       threshold=0.45), seed)


def spiky(seed: int = 0) -> Style:
    """Short spiky hair with pointed bangs (a shonen look)."""
    rng = np.random.default_rng(seed)
    groups = [
        Group((-50, 50), 52, 7, 1.0, 0.38, lift=0.5, forward=0.5, stiffness=0.85, gravity=0.5),
        Group((60, 115), 36, 5, 1.0, 0.40, lift=0.7, stiffness=0.85, gravity=0.5),
        Group((-115, -60), 36, 5, 1.0, 0.40, lift=0.7, stiffness=0.85, gravity=0.5),
        Group((125, 235), 30, 8, 1.1, 0.44, lift=0.7, stiffness=0.85, gravity=0.5),
        Group((110, 250), 58, 7, 1.15, 0.44, lift=0.9, stiffness=0.85, gravity=0.4, offset=0.06),
        Group((0, 360), 76, 7, 1.0, 0.42, lift=1.0, stiffness=0.85, gravity=0.4, offset=0.08),
    ]
    return _finish("spiky", _grow(groups, rng), _shading((0.55, 0.22, 0.10), (0.86, 0.45, 0.18), (0.98, 0.66, 0.34),
                                                        threshold=0.6), seed)


def side_swept(seed: int = 0) -> Style:
    """Shoulder-length hair with asymmetric bangs swept to one side."""
    rng = np.random.default_rng(seed)
    groups = [
        Group((-62, 38), 56, 9, 1.45, 0.34, lift=0.3, sweep=1.6, forward=0.35, stiffness=0.45),
        Group((62, 118), 40, 5, 2.3, 0.42, lift=0.3, stiffness=0.3),
        Group((-118, -62), 40, 5, 2.3, 0.42, lift=0.3, stiffness=0.3),
        Group((128, 232), 30, 9, 2.4, 0.46, lift=0.3, stiffness=0.3),
        Group((140, 220), 62, 7, 2.5, 0.46, lift=0.3, stiffness=0.3, offset=0.08),
        Group((70, 290), 78, 8, 2.0, 0.44, lift=0.25, stiffness=0.3, offset=0.1),
        Group((-50, 40), 76, 4, 1.6, 0.42, lift=0.25, sweep=1.2, forward=0.3, stiffness=0.4, offset=0.1),
    ]
    return _finish("side_swept", _grow(groups, rng), _shading((0.46, 0.30, 0.12), (0.70, 0.50, 0.24), (0.86, 0.70, 0.40),
                                                             threshold=0.44), seed)


TEMPLATES: dict[str, tuple[Callable[[int], Style], str]] = {
    "bob": (bob, "chin-length bob, blunt straight bangs"),
    "long": (long, "waist-length straight hair, middle-parted bangs"),
    "spiky": (spiky, "short spiky hair, pointed bangs"),
    "side_swept": (side_swept, "shoulder length, asymmetric side-swept bangs"),
}


def template(name: str, seed: int = 0) -> Style:
    try:
        make, _ = TEMPLATES[name]
    except KeyError:
        raise DiffhairError(f"unknown template {name!r}; choose from {', '.join(TEMPLATES)}") from None
    return make(seed)
