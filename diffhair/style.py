"""The style file: a versioned JSON description of a hairstyle and its toon shading.

A style is plain data: strands of control points with a width and a relative depth level, the
head sphere, and the shading parameters of the paper's three passes. ``docs/style.schema.json``
is its JSON Schema and ``docs/style-format.md`` explains each field. Loading validates every
field and names the bad one (``strands[3].points: needs at least 2 points, got 1``); nothing in
a style file is ever executed.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from .errors import StyleError

FORMAT = "diffhair-style"
#: The version this diffhair writes, and those it reads: version 2 added the body under the
#: head (``head.body``); a version 1 file is a style with no body.
VERSION = 2
READS = (1, 2)

#: Limits that keep a hostile file from eating memory or time.
MAX_FILE_BYTES = 128 * 1024 * 1024
MAX_STRANDS = 4096
MAX_POINTS_PER_STRAND = 256
MAX_PARTICLES = 200_000
MAX_COORD = 1.0e4


@dataclass
class Tones:
    """A toon ramp: ``len(colors) == len(thresholds) + 1``; tone i covers thresholds[i-1] <= N.L < thresholds[i]."""

    thresholds: list[float]
    colors: list[tuple[float, float, float]]


@dataclass
class Specular:
    """The paper's highlight (3.4.2): ``K_s * lightColor * max(L.W, 0)^shininess`` with
    ``W = normalize(N w + normalize(T) (1 - w))``, thresholded, merged and linked into strips."""

    ks: float = 1.0
    weight: float = 0.7
    shininess: float = 8.0
    threshold: float = 0.5
    merge_distance: float = 0.35  # links between marked points farther apart than this are cut
    link_distance: float = 0.9  # merged points of neighbouring strands closer than this are linked
    strip_width: float = 0.25  # world units, across the strip
    zigzag: float = 1.0  # tooth depth as a fraction of the strip width
    color: tuple[float, float, float] = (1.0, 1.0, 1.0)


@dataclass
class Outline:
    threshold: float = 0.35  # normalised Sobel response at which a line is half ink
    color: tuple[float, float, float] = (0.06, 0.04, 0.06)


@dataclass
class Shading:
    light_direction: tuple[float, float, float] = (0.15, 0.8, 0.58)  # towards the light, world space
    light_color: tuple[float, float, float] = (1.0, 1.0, 1.0)
    hair_tones: Tones = field(default_factory=lambda: Tones(
        [-0.05, 0.55], [(0.30, 0.22, 0.42), (0.50, 0.38, 0.66), (0.64, 0.52, 0.80)]))
    skin_tones: Tones = field(default_factory=lambda: Tones(
        [0.15], [(0.93, 0.76, 0.68), (1.0, 0.90, 0.84)]))
    outline: Outline = field(default_factory=Outline)
    specular: Specular = field(default_factory=Specular)


@dataclass
class Strand:
    points: np.ndarray  # (n, 3) control points, root first
    width: float  # billboard width at f(t) = 1, world units
    level: int  # relative depth level: 0 back, 1 middle, 2 front


@dataclass
class Style:
    name: str
    strands: list[Strand]
    head_center: tuple[float, float, float] = (0.0, 0.0, 0.0)
    head_radius: float = 1.0
    #: Capsules of the neck and shoulders under the head, (ax, ay, az, bx, by, bz, radius)
    #: each (:mod:`diffhair.body`); empty: the head alone.
    body: tuple[tuple[float, ...], ...] = ()
    particles: int = 2000  # billboard particles over all strands, shared in proportion to length
    shift_x: float = 0.2  # the width profile's shift (paper 3.1.1)
    specular_ratio: float = 0.4  # specular sample points per particle (the paper: 737 / 1871)
    seed: int = 0
    shading: Shading = field(default_factory=Shading)

    def replace(self, **changes) -> "Style":
        return replace(self, **changes)


# ----------------------------------------------------------------------------- writing


def style_to_dict(style: Style) -> dict[str, Any]:
    sh = style.shading
    return {
        "format": FORMAT,
        "version": VERSION,
        "name": style.name,
        "head": {"center": _floats(style.head_center), "radius": float(style.head_radius),
                 **({"body": [{"a": _floats(c[0:3]), "b": _floats(c[3:6]), "radius": float(c[6])}
                              for c in style.body]} if len(style.body) else {})},
        "model": {"particles": int(style.particles), "shift_x": float(style.shift_x),
                  "specular_ratio": float(style.specular_ratio), "seed": int(style.seed)},
        # Every float as Python's shortest repr that reads back exactly: save-load is the identity.
        "strands": [{"points": np.asarray(s.points, dtype=np.float64).tolist(),
                     "width": float(s.width), "level": int(s.level)} for s in style.strands],
        "shading": {
            "light_direction": _floats(sh.light_direction),
            "light_color": _floats(sh.light_color),
            "hair_tones": _tones_dict(sh.hair_tones),
            "skin_tones": _tones_dict(sh.skin_tones),
            "outline": {"threshold": float(sh.outline.threshold), "color": _floats(sh.outline.color)},
            "specular": {k: (_floats(v) if k == "color" else float(v)) for k, v in asdict(sh.specular).items()},
        },
    }


def save_style(style: Style, path: str | os.PathLike) -> None:
    """Write atomically: a temporary file in the same folder, then a rename."""
    from .io import atomic_write_bytes

    # Readable structure, but one strand a line: the largest style stays well inside the limit.
    parts = []
    for key, value in style_to_dict(style).items():
        if key == "strands":
            rows = ",\n".join("  " + json.dumps(st, separators=(",", ":"), allow_nan=False) for st in value)
            parts.append(f' "strands": [\n{rows}\n ]')
        else:
            parts.append(f" {json.dumps(key)}: " + json.dumps(value, indent=1, allow_nan=False).replace("\n", "\n "))
    text = "{\n" + ",\n".join(parts) + "\n}"
    atomic_write_bytes(Path(path), (text + "\n").encode("utf-8"))


def _floats(v) -> list[float]:
    return [float(x) for x in v]


def _tones_dict(t: Tones) -> dict[str, Any]:
    return {"thresholds": _floats(t.thresholds), "colors": [_floats(c) for c in t.colors]}


# ----------------------------------------------------------------------------- reading


def load_style(path: str | os.PathLike) -> Style:
    path = Path(path)
    try:
        size = path.stat().st_size
        if size > MAX_FILE_BYTES:
            raise StyleError(f"{path}: style file is {size} bytes, over the {MAX_FILE_BYTES} byte limit")
        data = path.read_bytes()
    except OSError as e:
        raise StyleError(f"{path}: cannot read style file ({e.strerror or e})") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise StyleError(f"{path}: not UTF-8 text (byte {e.start})") from None
    try:
        raw = json.loads(text, parse_constant=_reject_constant)
    except RecursionError:
        raise StyleError(f"{path}: JSON nested too deeply") from None
    except ValueError as e:
        raise StyleError(f"{path}: not valid JSON ({e})") from None
    try:
        return style_from_dict(raw)
    except StyleError as e:
        raise StyleError(f"{path}: {e}") from None


def _reject_constant(name: str):
    raise ValueError(f"{name} is not allowed in a style file")


def style_from_dict(d: Any) -> Style:
    """Validate a parsed style file; raises :class:`StyleError` naming the first bad field."""
    _obj(d, "style")
    if d.get("format") != FORMAT:
        raise StyleError(f"format: expected {FORMAT!r}, got {d.get('format')!r}")
    version = d.get("version")
    if not isinstance(version, int) or isinstance(version, bool) or version not in READS:
        raise StyleError(f"version: this diffhair reads versions {', '.join(map(str, READS))}, got {version!r}")
    name = d.get("name", "style")
    if not isinstance(name, str) or len(name) > 200:
        raise StyleError("name: expected a string of at most 200 characters")

    head = _obj(_req(d, "head", ""), "head")
    center = _vec(_req(head, "center", "head."), "head.center", 3)
    radius = _num(_req(head, "radius", "head."), "head.radius", 1e-3, MAX_COORD)
    body = _body(head.get("body", []) if version >= 2 else [], "head.body")

    model = _obj(d.get("model", {}), "model")
    particles = _int(model.get("particles", 2000), "model.particles", 2, MAX_PARTICLES)
    shift_x = _num(model.get("shift_x", 0.2), "model.shift_x", 0.0, 10.0)
    spec_ratio = _num(model.get("specular_ratio", 0.4), "model.specular_ratio", 0.05, 1.0)
    seed = _int(model.get("seed", 0), "model.seed", 0, 2**31 - 1)

    raw_strands = _req(d, "strands", "")
    if not isinstance(raw_strands, list):
        raise StyleError(f"strands: expected a list, got {_kind(raw_strands)}")
    if not raw_strands:
        raise StyleError("strands: needs at least 1 strand, got 0")
    if len(raw_strands) > MAX_STRANDS:
        raise StyleError(f"strands: at most {MAX_STRANDS} strands, got {len(raw_strands)}")
    strands = [_strand(s, f"strands[{i}]") for i, s in enumerate(raw_strands)]
    if particles < 2 * len(strands):
        raise StyleError(f"model.particles: needs at least 2 per strand ({2 * len(strands)}), got {particles}")

    sh = _obj(d.get("shading", {}), "shading")
    default = Shading()
    spec_d = _obj(sh.get("specular", {}), "shading.specular")
    ds = default.specular
    specular = Specular(
        ks=_num(spec_d.get("ks", ds.ks), "shading.specular.ks", 0.0, 100.0),
        weight=_num(spec_d.get("weight", ds.weight), "shading.specular.weight", 0.0, 1.0),
        shininess=_num(spec_d.get("shininess", ds.shininess), "shading.specular.shininess", 0.1, 1000.0),
        threshold=_num(spec_d.get("threshold", ds.threshold), "shading.specular.threshold", 0.0, 100.0),
        merge_distance=_num(spec_d.get("merge_distance", ds.merge_distance), "shading.specular.merge_distance", 0.0, MAX_COORD),
        link_distance=_num(spec_d.get("link_distance", ds.link_distance), "shading.specular.link_distance", 0.0, MAX_COORD),
        strip_width=_num(spec_d.get("strip_width", ds.strip_width), "shading.specular.strip_width", 0.0, MAX_COORD),
        zigzag=_num(spec_d.get("zigzag", ds.zigzag), "shading.specular.zigzag", 0.0, 4.0),
        color=_color(spec_d.get("color", list(ds.color)), "shading.specular.color"),
    )
    out_d = _obj(sh.get("outline", {}), "shading.outline")
    outline = Outline(
        threshold=_num(out_d.get("threshold", default.outline.threshold), "shading.outline.threshold", 1e-3, 10.0),
        color=_color(out_d.get("color", list(default.outline.color)), "shading.outline.color"),
    )
    light = _vec(sh.get("light_direction", list(default.light_direction)), "shading.light_direction", 3)
    if math.hypot(*light) < 1e-6:
        raise StyleError("shading.light_direction: must not be the zero vector")
    shading = Shading(
        light_direction=light,
        light_color=_color(sh.get("light_color", list(default.light_color)), "shading.light_color"),
        hair_tones=_tones(sh.get("hair_tones", _tones_dict(default.hair_tones)), "shading.hair_tones"),
        skin_tones=_tones(sh.get("skin_tones", _tones_dict(default.skin_tones)), "shading.skin_tones"),
        outline=outline,
        specular=specular,
    )
    return Style(name=name, strands=strands, head_center=center, head_radius=radius, body=body, particles=particles,
                 shift_x=shift_x, specular_ratio=spec_ratio, seed=seed, shading=shading)


def _body(raw: Any, path: str) -> tuple[tuple[float, ...], ...]:
    from .body import MAX_CAPSULES

    if not isinstance(raw, list):
        raise StyleError(f"{path}: expected a list of capsules, got {_kind(raw)}")
    if len(raw) > MAX_CAPSULES:
        raise StyleError(f"{path}: at most {MAX_CAPSULES} capsules, got {len(raw)}")
    out = []
    for i, c in enumerate(raw):
        p = f"{path}[{i}]"
        _obj(c, p)
        a = _vec(_req(c, "a", p + "."), p + ".a", 3)
        b = _vec(_req(c, "b", p + "."), p + ".b", 3)
        out.append((*a, *b, _num(_req(c, "radius", p + "."), p + ".radius", 1e-3, MAX_COORD)))
    return tuple(out)


def _strand(s: Any, path: str) -> Strand:
    _obj(s, path)
    pts = _req(s, "points", path + ".")
    if not isinstance(pts, list):
        raise StyleError(f"{path}.points: expected a list of [x, y, z], got {_kind(pts)}")
    if len(pts) < 2:
        raise StyleError(f"{path}.points: needs at least 2 points, got {len(pts)}")
    if len(pts) > MAX_POINTS_PER_STRAND:
        raise StyleError(f"{path}.points: at most {MAX_POINTS_PER_STRAND} points, got {len(pts)}")
    arr = np.array([_vec(p, f"{path}.points[{j}]", 3) for j, p in enumerate(pts)], dtype=np.float64)
    # Repeated points are fine (the spline copes); a strand of one repeated point has no length,
    # so no tangent, normal or width profile.
    if np.ptp(arr, axis=0).max() <= 1e-9 * max(1.0, np.abs(arr).max()):
        raise StyleError(f"{path}.points: all points coincide (at {arr[0].tolist()}); a strand needs a length")
    width = _num(_req(s, "width", path + "."), f"{path}.width", 1e-4, MAX_COORD)
    level = _int(s.get("level", 1), f"{path}.level", 0, 2)
    return Strand(arr, width, level)


def _tones(t: Any, path: str) -> Tones:
    _obj(t, path)
    thr = _req(t, "thresholds", path + ".")
    cols = _req(t, "colors", path + ".")
    if not isinstance(thr, list) or not isinstance(cols, list):
        raise StyleError(f"{path}: thresholds and colors must be lists")
    if not 1 <= len(thr) <= 7:
        raise StyleError(f"{path}.thresholds: needs 1 to 7 thresholds (2 to 8 tones), got {len(thr)}")
    thresholds = [_num(x, f"{path}.thresholds[{i}]", -1.0, 1.0) for i, x in enumerate(thr)]
    if any(b <= a for a, b in zip(thresholds, thresholds[1:])):
        raise StyleError(f"{path}.thresholds: must increase strictly, got {thresholds}")
    if len(cols) != len(thr) + 1:
        raise StyleError(f"{path}.colors: needs {len(thr) + 1} colours for {len(thr)} thresholds, got {len(cols)}")
    return Tones(thresholds, [_color(c, f"{path}.colors[{i}]") for i, c in enumerate(cols)])


def _req(d: dict, key: str, prefix: str) -> Any:
    if key not in d:
        raise StyleError(f"{prefix}{key}: missing")
    return d[key]


def _obj(v: Any, path: str) -> dict:
    if not isinstance(v, dict):
        raise StyleError(f"{path}: expected an object, got {_kind(v)}")
    return v


def _num(v: Any, path: str, lo: float, hi: float) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise StyleError(f"{path}: expected a number, got {_kind(v)}")
    if not math.isfinite(v):
        raise StyleError(f"{path}: expected a finite number, got {v}")
    if not lo <= v <= hi:
        raise StyleError(f"{path}: expected a number in [{lo:g}, {hi:g}], got {v:g}")
    return float(v)


def _int(v: Any, path: str, lo: int, hi: int) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise StyleError(f"{path}: expected an integer, got {_kind(v)}")
    if not lo <= v <= hi:
        raise StyleError(f"{path}: expected an integer in [{lo}, {hi}], got {v}")
    return v


def _vec(v: Any, path: str, n: int) -> tuple[float, ...]:
    if not isinstance(v, list) or len(v) != n:
        raise StyleError(f"{path}: expected a list of {n} numbers, got {_kind(v)}")
    return tuple(_num(x, f"{path}[{i}]", -MAX_COORD, MAX_COORD) for i, x in enumerate(v))


def _color(v: Any, path: str) -> tuple[float, float, float]:
    c = _vec(v, path, 3)
    if not all(0.0 <= x <= 1.0 for x in c):
        raise StyleError(f"{path}: colour channels must lie in [0, 1], got {list(c)}")
    return c  # type: ignore[return-value]


def _kind(v: Any) -> str:
    if isinstance(v, list):
        return f"a list of {len(v)}"
    if isinstance(v, dict):
        return "an object"
    if isinstance(v, str):
        return f"the string {v[:40]!r}"
    if v is None:
        return "null"
    return f"{type(v).__name__} {v!r}"
