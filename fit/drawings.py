"""Procedural anime-style drawings with ground truth, for measuring target preparation (and,
later, fits) on drawings nobody tuned on.

Each seed draws one character, face roughly frontal, in the ways real illustrations make
segmentation hard: backgrounds (flat, gradient, a textured wall, a poster), hair of any colour
(black, white, skin-like, vivid) drawn flat, soft or airbrushed, with shadow and highlight bands,
fringes, side locks, long hair, twin tails or a crown of spikes, often running off the image;
face features (eyes with highlights, brows, mouth, blush), glasses, accessories on the hair
(clips, ribbons, a headset), a dark collar, a hand near the hair; outlines of several widths or
none; in-plane tilt; soft upscaling and JPEG. ``kind="lines"`` draws the same character as line
art (ink only, with hatching in the hair's shadows). ``kind="flat"`` draws the kind of drawing in
docs/drawings: the head and its hair alone on plain paper, flat cel shading, outlined, upright,
with no face features, accessories, body or compression.

Ground truth comes from the same shapes: ``hair`` is the visible hair (fill regions, lines
mid-way, as the drawings in docs/drawings), ``face_box`` the face (cheek to cheek, a face
width up from the chin), as ``--head-box`` means it. Everything is drawn at twice the size and
box-filtered down, so edges are anti-aliased like a rasterised vector drawing.

Tune on one range of seeds and report on another (``segment_eval`` and docs/fitting.md say which).
"""

from __future__ import annotations

import io
from dataclasses import dataclass, field

import numpy as np
from PIL import Image
from scipy import ndimage
from skimage import color, draw

HAIR, FACE, OTHER = 1, 2, 3  # owners of the fill regions (ground truth)
KINDS = ("color", "lines", "flat")


def mode_of(kind: str) -> str:
    """The fit's and the segmentation's mode for a drawing of ``kind``: flat drawings are colour."""
    return "lines" if kind == "lines" else "color"


@dataclass
class Drawing:
    rgb: np.ndarray  # (H, W, 3) float in [0, 1]
    hair: np.ndarray  # (H, W) bool, the visible hair
    hair_lines: np.ndarray  # (H, W) bool, the drawn lines on and round the hair (no hatching): outline truth
    face_box: tuple[float, float, float, float]
    seed: int
    kind: str
    traits: dict = field(default_factory=dict)  # what was drawn, for contact sheets and debugging


class _Canvas:
    """Fill regions painted back to front at twice the output size, each with its outline."""

    def __init__(self, size: int, rng: np.random.Generator, line_width: float, line_art: bool):
        self.n = 2 * size
        self.rgb = np.ones((self.n, self.n, 3))
        self.owner = np.zeros((self.n, self.n), np.int8)
        self.ink = np.zeros((self.n, self.n))  # line-art layer (line mode), 1 = ink
        self.rng = rng
        self.lw = 2 * line_width
        self.line_art = line_art
        self.yy, self.xx = np.mgrid[0:self.n, 0:self.n]

    def mask(self, poly: np.ndarray) -> np.ndarray:
        m = np.zeros((self.n, self.n), bool)
        rr, cc = draw.polygon(2 * poly[:, 1], 2 * poly[:, 0], m.shape)
        m[rr, cc] = True
        return m

    def paint(self, m: np.ndarray, fill, owner: int, line=None, width: float | None = None) -> None:
        """Fill ``m`` (a colour, or an (n, n, 3) image), then ink its boundary centred on it."""
        if not m.any():
            return
        fill = np.broadcast_to(np.asarray(fill, float), self.rgb.shape) if np.ndim(fill) < 3 else fill
        self.rgb[m] = fill[m]
        self.owner[m] = owner
        self.ink[m] = 0.0  # what it covers is hidden, lines included
        lw = self.lw if width is None else 2 * width
        if lw > 0:
            r = max(1, int(round(lw / 2)))
            ys, xs = np.nonzero(m)  # the ring's box: dilating the whole canvas is slow
            box = (slice(max(ys.min() - r - 1, 0), ys.max() + r + 2), slice(max(xs.min() - r - 1, 0), xs.max() + r + 2))
            sub = m[box]
            ring = np.zeros_like(m)
            ring[box] = ndimage.binary_dilation(sub, iterations=r) & ~ndimage.binary_erosion(sub, iterations=r)
            self.ink[ring] = 1.0
            if line is not None and not self.line_art:
                self.rgb[ring] = line

    def stroke(self, pts: np.ndarray, width: float, colour, owner: int | None = None) -> None:
        """A polyline of ``width`` output pixels (eyelashes, brows, hatching, glasses)."""
        m = np.zeros((self.n, self.n), bool)
        for a, b in zip(pts[:-1], pts[1:]):
            rr, cc = draw.line(*np.round(2 * a[::-1]).astype(int), *np.round(2 * b[::-1]).astype(int))
            ok = (rr >= 0) & (rr < self.n) & (cc >= 0) & (cc < self.n)
            m[rr[ok], cc[ok]] = True
        m = ndimage.binary_dilation(m, iterations=max(1, int(round(width))))
        self.ink[m] = 1.0
        if not self.line_art:
            self.rgb[m] = colour
        if owner is not None:
            self.owner[m] = owner


class _Frame:
    """Face-centred coordinates (units of the face width, y down) to output pixels."""

    def __init__(self, centre, face_width: float, tilt_deg: float):
        self.c = np.asarray(centre, float)
        self.s = face_width
        t = np.radians(tilt_deg)
        self.r = np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]])

    def __call__(self, pts) -> np.ndarray:
        return self.c + self.s * (np.asarray(pts, float) @ self.r.T)


def _ellipse(cx, cy, a, b, n=96, start=0.0, stop=2 * np.pi) -> np.ndarray:
    t = np.linspace(start, stop, n)
    return np.stack([cx + a * np.cos(t), cy + b * np.sin(t)], axis=1)


def _face_outline() -> np.ndarray:
    """A face of width 1: a round forehead and cheeks narrowing to a pointed chin at y = 0.5."""
    t = np.linspace(0, 2 * np.pi, 160, endpoint=False)
    x, y = 0.5 * np.cos(t), 0.5 * np.sin(t)
    low = np.clip(y / 0.5, 0, 1)
    x = x * (1 - 0.45 * low ** 1.6)
    y = np.where(y > 0, y * (1 + 0.12 * low), y * 1.1)
    pts = np.stack([x, y], 1)
    return pts * np.array([1.0, 0.5 / pts[:, 1].max()])  # chin exactly at y = 0.5


def _zigzag(x0, x1, y_base, y_tip, n, rng, jitter=0.15) -> np.ndarray:
    """A row of ``n`` spikes from x0 to x1, bases at y_base, tips down to about y_tip."""
    xs = np.linspace(x0, x1, 2 * n + 1)
    ys = np.where(np.arange(2 * n + 1) % 2 == 1, y_tip, y_base)
    ys = ys + jitter * (y_tip - y_base) * rng.uniform(-1, 1, len(ys))
    xs = xs + 0.3 * (x1 - x0) / (2 * n) * rng.uniform(-1, 1, len(xs)) * (np.arange(len(xs)) % 2)
    return np.stack([xs, ys], 1)


def _lock(root, tip, w_root, bend, n=24) -> np.ndarray:
    """A tapered lock from ``root`` to ``tip`` (width ``w_root`` at the root), bent sideways."""
    root, tip = np.asarray(root, float), np.asarray(tip, float)
    t = np.linspace(0, 1, n)[:, None]
    d = tip - root
    perp = np.array([-d[1], d[0]]) / (np.linalg.norm(d) + 1e-9)
    mid = root + t * d + bend * np.sin(np.pi * t) * perp * np.linalg.norm(d)
    w = 0.5 * w_root * (1 - t) ** 0.8
    return np.concatenate([mid + w * perp, (mid - w * perp)[::-1]])


def _hair_colours(rng) -> tuple[np.ndarray, str]:
    kind = rng.choice(["black", "white", "skin", "brown", "vivid", "vivid"])
    if kind == "black":
        base = color.hsv2rgb([[[rng.uniform(0.55, 0.75), 0.3, rng.uniform(0.12, 0.22)]]])[0, 0]
    elif kind == "white":
        base = color.hsv2rgb([[[rng.uniform(0, 1), rng.uniform(0.0, 0.12), rng.uniform(0.85, 0.95)]]])[0, 0]
    elif kind == "skin":
        base = color.hsv2rgb([[[rng.uniform(0.05, 0.1), rng.uniform(0.2, 0.35), rng.uniform(0.85, 0.95)]]])[0, 0]
    elif kind == "brown":
        base = color.hsv2rgb([[[rng.uniform(0.05, 0.1), rng.uniform(0.5, 0.7), rng.uniform(0.35, 0.6)]]])[0, 0]
    else:
        base = color.hsv2rgb([[[rng.uniform(0, 1), rng.uniform(0.4, 0.8), rng.uniform(0.5, 0.9)]]])[0, 0]
    return base, str(kind)


def _background(cv: _Canvas, rng, traits) -> None:
    kind = rng.choice(["flat", "gradient", "wall", "poster", "dark"])
    traits["background"] = str(kind)
    n = cv.n
    a = color.hsv2rgb([[[rng.uniform(0, 1), rng.uniform(0, 0.4), rng.uniform(0.6, 1.0)]]])[0, 0]
    b = color.hsv2rgb([[[rng.uniform(0, 1), rng.uniform(0, 0.6), rng.uniform(0.3, 0.9)]]])[0, 0]
    t = (cv.yy / n)[..., None]
    if kind == "flat":
        img = np.broadcast_to(a, (n, n, 3)).copy()
    elif kind == "dark":
        img = np.broadcast_to(0.35 * b, (n, n, 3)).copy()
    elif kind == "gradient":
        img = a * (1 - t) + b * t
    else:  # a textured wall: noise and mortar lines, sometimes with a poster on it
        noise = ndimage.gaussian_filter(rng.standard_normal((n, n)), rng.uniform(1, 4))
        img = a * (0.9 + 0.6 * noise[..., None] / (np.abs(noise).max() + 1e-9) * 0.3)
        brick = ((cv.yy // int(n / rng.uniform(8, 16))) % 2 == 0)
        mortar = (cv.yy % int(n / rng.uniform(8, 16)) < 3) | ((cv.xx + 40 * brick) % int(n / 6) < 3)
        img[mortar] *= 0.75
        if kind == "poster":
            x0, y0 = rng.uniform(0, 0.5) * n, rng.uniform(0, 0.4) * n
            w, h = rng.uniform(0.3, 0.5) * n, rng.uniform(0.4, 0.6) * n
            m = (cv.xx > x0) & (cv.xx < x0 + w) & (cv.yy > y0) & (cv.yy < y0 + h)
            img[m] = b
            for _ in range(4):  # shapes and "text" on the poster
                cx, cy = x0 + rng.uniform(0, w), y0 + rng.uniform(0, h)
                rr, cc = draw.disk((cy, cx), rng.uniform(0.03, 0.1) * n, shape=(n, n))
                img[rr, cc] = color.hsv2rgb([[[rng.uniform(0, 1), rng.uniform(0.3, 1), rng.uniform(0.1, 1)]]])[0, 0]
    cv.rgb[:] = np.clip(img, 0, 1)


def _shaded_hair(cv: _Canvas, f: _Frame, base, rng, traits, shading: str | None = None) -> np.ndarray:
    """The hair's fill image: base tone, a shadow band low on the hair, a highlight band across
    the crown; edges hard (flat cel), blurred (soft) or a smooth gradient (airbrushed), drawn at
    random unless ``shading`` is given."""
    shading = shading or rng.choice(["flat", "flat", "soft", "airbrush"])
    traits["shading"] = str(shading)
    lab = color.rgb2lab(base[None, None])[0, 0]
    dark = color.lab2rgb((lab - [rng.uniform(12, 25), 0, 0])[None, None])[0, 0]
    light = color.lab2rgb((lab + [rng.uniform(10, 22), 0, 0])[None, None])[0, 0]
    # Coordinates of the face frame, per pixel.
    p = (np.stack([cv.xx, cv.yy], -1) / 2.0 - f.c) @ f.r / f.s
    u, v = p[..., 0], p[..., 1]
    shadow = v + 0.05 * np.sin(u * rng.uniform(8, 16)) > rng.uniform(0.0, 0.35)
    ring = np.abs(np.hypot(u, (v + 0.25) * 1.1) - rng.uniform(0.5, 0.62))
    band = (ring < rng.uniform(0.03, 0.06) + 0.015 * np.sin(u * 40)) & (v < -0.2) & (rng.uniform() < 0.8)
    if shading == "airbrush":
        t = np.clip((v + 0.9) / 1.6, 0, 1)[..., None]
        img = light * (1 - t) + dark * t
        img = img + (0.6 * np.exp(-(ring / 0.06) ** 2) * (v < -0.2))[..., None] * (light - base)
        return np.clip(img, 0, 1)
    img = np.where(shadow[..., None], dark, base)
    img = np.where(band[..., None], light, img)
    if shading == "soft":
        img = np.stack([ndimage.gaussian_filter(img[..., k], rng.uniform(3, 8)) for k in range(3)], -1)
    return img


def _hair_shapes(f: _Frame, rng, style: str, traits: dict):
    """Back hair and front hair polygons (face frame), by style."""
    back, front = [], []
    crown = _ellipse(0, -0.2, 0.68, 0.72)
    if style in ("long", "twintails"):
        length = rng.uniform(1.3, 2.6)
        hang = np.concatenate([
            _ellipse(0, -0.2, 0.7, 0.74, n=48, start=np.pi, stop=2 * np.pi),
            [[0.8, length * 0.6], *_zigzag(0.8, -0.8, length, length + 0.15, 6, rng), [-0.8, length * 0.6]],
        ])
        back.append(hang if style == "long" else crown)
    else:
        back.append(crown)
    if style == "bob":
        back.append(np.concatenate([_ellipse(0, -0.1, 0.72, 0.7, n=48, start=np.pi, stop=2 * np.pi),
                                    _zigzag(0.72, -0.72, 0.55, 0.7, 5, rng)]))
    if style == "twintails":
        for s in (-1, 1):
            root = (s * 0.55, -0.45)
            tip = (s * rng.uniform(0.9, 1.6), rng.uniform(1.5, 2.8))
            back.append(_lock(root, tip, rng.uniform(0.35, 0.5), -s * 0.15))
    if style == "spiky":
        for a in np.linspace(-2.6, -0.5, 7):
            d = np.array([np.cos(a), np.sin(a)])
            base = np.array([0, -0.2]) + 0.55 * d
            back.append(_lock(base - 0.1 * d, base + rng.uniform(0.45, 0.8) * d, 0.3, rng.uniform(-0.1, 0.1)))
    # The fringe: the crown's top cut by a row of spikes down to about the brows.
    tips = rng.uniform(-0.12, 0.02)
    zig = _zigzag(0.62, -0.62, -0.28, tips, int(rng.integers(3, 7)), rng)
    swept = rng.uniform(-0.15, 0.15)  # a fringe swept to one side
    zig[:, 0] += swept * (zig[:, 1] + 0.28)
    front.append(np.concatenate([_ellipse(0, -0.22, 0.66, 0.62, n=48, start=np.pi, stop=2 * np.pi), zig]))
    for s in (-1, 1):  # side locks beside the cheeks
        if rng.uniform() < 0.8:
            front.append(_lock((s * 0.5, -0.3), (s * rng.uniform(0.45, 0.65), rng.uniform(0.35, 0.9)),
                               rng.uniform(0.12, 0.22), s * rng.uniform(-0.05, 0.1)))
    if rng.uniform() < 0.4:  # an ahoge
        traits["ahoge"] = True
        front.append(_lock((0.02, -0.9), (rng.uniform(-0.3, 0.3), -1.2), 0.07, rng.uniform(-0.4, 0.4)))
    return [f(p) for p in back], [f(p) for p in front]


def generate(seed: int, size: int = 512, kind: str = "color") -> Drawing:
    """One drawing (``kind`` color, lines or flat) of ``size`` x ``size`` pixels from ``seed``."""
    if kind not in KINDS:
        raise ValueError(f"kind {kind!r}: expected one of {', '.join(KINDS)}")
    rng = np.random.default_rng(seed)
    traits: dict = {}
    lines, flat = kind == "lines", kind == "flat"
    if flat:
        lw = float(rng.choice([1.5, 2.5]))
    else:
        lw = 0.0 if (not lines and rng.uniform() < 0.25) else float(rng.choice([1.0, 1.5, 2.5]))
    traits["line_width"] = lw
    cv = _Canvas(size, rng, lw, lines)
    face_w = size * rng.uniform(0.26, 0.4)
    centre = (size * rng.uniform(0.4, 0.6), size * rng.uniform(0.42, 0.55))
    if flat:
        tilt = float(rng.uniform(-3, 3))
    else:
        tilt = float(rng.uniform(-22, 22)) if rng.uniform() < 0.5 else float(rng.uniform(-5, 5))
    traits["tilt_deg"] = round(tilt, 1)
    f = _Frame(centre, face_w, tilt)
    if flat:
        paper = color.hsv2rgb([[[rng.uniform(0.05, 0.12), rng.uniform(0.0, 0.1), rng.uniform(0.94, 1.0)]]])[0, 0]
        cv.rgb[:] = paper
        traits["background"] = "paper"
    elif not lines:
        _background(cv, rng, traits)
    hair_rgb, hair_kind = _hair_colours(rng)
    traits["hair"] = hair_kind
    skin = color.hsv2rgb([[[rng.uniform(0.04, 0.08), rng.uniform(0.08, 0.22), rng.uniform(0.92, 1.0)]]])[0, 0]
    ink = np.array([0.1, 0.08, 0.1]) if rng.uniform() < 0.6 else 0.45 * hair_rgb
    style = str(rng.choice(["bob", "long", "twintails", "spiky", "long"]))
    traits["style"] = style
    fill = _shaded_hair(cv, f, hair_rgb, rng, traits, shading="flat" if flat else None)
    back, front = _hair_shapes(f, rng, style, traits)
    for p in back:
        cv.paint(cv.mask(p), fill, HAIR, ink)
    if flat:  # the head alone, as in docs/drawings
        cv.paint(cv.mask(f(_face_outline())), skin, FACE, ink)
        for p in front:
            cv.paint(cv.mask(p), fill, HAIR, ink)
        rgb, hair, hair_lines = _finish(cv, rng, size, False, traits, clean=True)
        box = (centre[0] - face_w / 2, centre[1] - face_w / 2, centre[0] + face_w / 2, centre[1] + face_w / 2)
        return Drawing(rgb, hair, hair_lines, tuple(float(v) for v in box), seed, kind, traits)
    # Neck and clothes (a collar, often dark).
    cv.paint(cv.mask(f(np.array([[-0.17, 0.2], [0.17, 0.2], [0.2, 0.85], [-0.2, 0.85]]))), skin * 0.93, OTHER, ink)
    cloth = color.hsv2rgb([[[rng.uniform(0, 1), rng.uniform(0, 0.7), rng.uniform(0.1, 0.9)]]])[0, 0]
    body = f(np.array([[-0.25, 0.75], [0.25, 0.75], [1.4, 1.2], [1.6, 4.0], [-1.6, 4.0], [-1.4, 1.2]]))
    cv.paint(cv.mask(body), cloth, OTHER, ink)
    if rng.uniform() < 0.5:
        traits["collar"] = True
        collar = f(np.array([[-0.3, 0.72], [0.0, 1.2], [0.3, 0.72], [0.9, 1.05], [0.0, 1.6], [-0.9, 1.05]]))
        cv.paint(cv.mask(collar), [0.1, 0.1, 0.18], OTHER, ink)
    # Ears, then the face.
    for s in (-1, 1):
        cv.paint(cv.mask(f(_ellipse(s * 0.5, 0.02, 0.07, 0.12))), skin * 0.95, OTHER, ink)
    face = cv.mask(f(_face_outline()))
    cv.paint(face, skin, FACE, ink)
    _face_features(cv, f, rng, hair_rgb, ink, traits)
    for p in front:
        cv.paint(cv.mask(p), fill, HAIR, ink)
    _accessories(cv, f, rng, skin, ink, traits)
    rgb, hair, hair_lines = _finish(cv, rng, size, lines, traits)
    box = (centre[0] - face_w / 2, centre[1] - face_w / 2, centre[0] + face_w / 2, centre[1] + face_w / 2)
    return Drawing(rgb, hair, hair_lines, tuple(float(v) for v in box), seed, kind, traits)


def _face_features(cv: _Canvas, f: _Frame, rng, hair_rgb, ink, traits) -> None:
    iris = color.hsv2rgb([[[rng.uniform(0, 1), rng.uniform(0.3, 0.9), rng.uniform(0.2, 0.7)]]])[0, 0]
    ey = rng.uniform(0.02, 0.12)
    for s in (-1, 1):
        cx = s * 0.2
        cv.paint(cv.mask(f(_ellipse(cx, ey, 0.11, 0.085))), [1, 1, 1], OTHER, ink, width=0.7)
        cv.paint(cv.mask(f(_ellipse(cx, ey + 0.01, 0.065, 0.08))), iris, OTHER, None, width=0)
        cv.paint(cv.mask(f(_ellipse(cx + 0.02, ey - 0.03, 0.022, 0.022))), [1, 1, 1], OTHER, None, width=0)
        cv.stroke(f(_ellipse(cx, ey + 0.02, 0.12, 0.1, n=12, start=1.1 * np.pi, stop=1.9 * np.pi)), 2.0,
                  np.array([0.08, 0.06, 0.08]), OTHER)
        cv.stroke(f(_ellipse(cx, ey - 0.06, 0.1, 0.05, n=10, start=1.15 * np.pi, stop=1.85 * np.pi)), 1.2,
                  0.6 * hair_rgb, OTHER)  # brows
        if rng.uniform() < 0.5:
            traits["blush"] = True
            blush = cv.mask(f(_ellipse(s * 0.26, ey + 0.14, 0.08, 0.035)))
            cv.rgb[blush] = 0.7 * cv.rgb[blush] + 0.3 * np.array([1.0, 0.5, 0.55])
    cv.stroke(f(np.array([[-0.05, 0.33], [0.05, 0.33]])), 1.0, np.array([0.5, 0.2, 0.2]), OTHER)  # mouth
    if rng.uniform() < 0.3:
        traits["glasses"] = True
        for s in (-1, 1):
            cv.stroke(f(_ellipse(s * 0.2, ey, 0.15, 0.11, n=40)), 1.2, np.array([0.15, 0.15, 0.2]), OTHER)
        cv.stroke(f(np.array([[-0.05, ey], [0.05, ey]])), 1.2, np.array([0.15, 0.15, 0.2]), OTHER)


def _accessories(cv: _Canvas, f: _Frame, rng, skin, ink, traits) -> None:
    vivid = color.hsv2rgb([[[rng.uniform(0, 1), rng.uniform(0.6, 1), rng.uniform(0.6, 1)]]])[0, 0]
    r = rng.uniform()
    if r < 0.25:
        traits["accessory"] = "clip"
        s = rng.choice([-1, 1])
        cv.paint(cv.mask(f(np.array([[s * 0.25, -0.4], [s * 0.45, -0.45], [s * 0.46, -0.38], [s * 0.26, -0.33]]))),
                 vivid, OTHER, ink)
    elif r < 0.45:
        traits["accessory"] = "ribbon"
        for s in (-1, 1):
            cv.paint(cv.mask(f(np.array([[0.3, -0.8], [0.3 + s * 0.25, -0.95], [0.3 + s * 0.25, -0.65]]))),
                     vivid, OTHER, ink)
    elif r < 0.6:
        traits["accessory"] = "headset"
        band = np.concatenate([_ellipse(0, -0.2, 0.74, 0.78, n=40, start=np.pi, stop=2 * np.pi),
                               _ellipse(0, -0.2, 0.68, 0.72, n=40, start=2 * np.pi, stop=np.pi)])
        grey = np.array([0.25, 0.25, 0.3])
        cv.paint(cv.mask(f(band)), grey, OTHER, ink)
        for s in (-1, 1):
            cv.paint(cv.mask(f(_ellipse(s * 0.62, -0.05, 0.1, 0.16))), grey, OTHER, ink)
    if rng.uniform() < 0.25:
        traits["hand"] = True
        s = rng.choice([-1, 1])
        hand = _ellipse(s * 0.75, rng.uniform(0.1, 0.6), 0.18, 0.22)
        cv.paint(cv.mask(f(hand)), skin, OTHER, ink)


def _finish(cv: _Canvas, rng, size: int, lines: bool, traits, clean: bool = False
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The drawing at its size, its hair and its hair lines; unless ``clean`` (a rasterised
    vector drawing), sometimes soft (upscaled), noisy and JPEG-compressed."""
    def down(a):
        return a.reshape(size, 2, size, 2, *a.shape[2:]).mean(axis=(1, 3))

    hair = down((cv.owner == HAIR).astype(float)) > 0.5
    # Lines within a line's width of the hair: its silhouette and the edges of the locks drawn
    # over it (the face's outline where it cuts the fringe too); hatching, added next, is shading.
    # A drawing without outlines (line width 0) has none: its few eye and brow strokes are not them.
    hair_lines = (down(cv.ink) > 0.5) & ndimage.binary_dilation(hair, iterations=int(np.ceil(cv.lw / 2)) + 1)
    hair_lines &= cv.lw > 0
    if lines:
        _hatching(cv, rng)
        paper = rng.uniform(0.9, 1.0)
        rgb = np.repeat((paper * (1 - down(cv.ink)))[..., None], 3, -1)
    else:
        rgb = down(cv.rgb)
    if clean:
        return rgb, hair, hair_lines
    if rng.uniform() < 0.35:  # upscaled: soft edges
        traits["soft_edges"] = True
        sigma = rng.uniform(0.8, 1.6)
        rgb = np.stack([ndimage.gaussian_filter(rgb[..., k], sigma) for k in range(3)], -1)
    rgb = np.clip(rgb + rng.normal(0, rng.uniform(0, 0.015), rgb.shape), 0, 1)
    if rng.uniform() < 0.4:
        q = int(rng.integers(55, 90))
        traits["jpeg"] = q
        buf = io.BytesIO()
        Image.fromarray(np.round(255 * rgb).astype(np.uint8)).save(buf, "JPEG", quality=q)
        rgb = np.asarray(Image.open(buf).convert("RGB"), float) / 255.0
    return rgb, hair, hair_lines


def _hatching(cv: _Canvas, rng) -> None:
    """Manga hatching: short parallel strokes on part of the hair."""
    if rng.uniform() < 0.5:
        return
    hair = cv.owner == HAIR
    ys, xs = np.nonzero(hair)
    if not len(ys):
        return
    angle = rng.uniform(0.3, 1.2)
    d = np.array([np.cos(angle), np.sin(angle)])
    for _ in range(60):
        k = rng.integers(len(ys))
        p = np.array([xs[k], ys[k]]) / 2.0
        cv.stroke(np.stack([p, p + rng.uniform(6, 14) * d]), 0.6, np.zeros(3))


def save(d: Drawing, path) -> None:
    Image.fromarray(np.round(255 * d.rgb).astype(np.uint8)).save(path)
