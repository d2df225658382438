"""Target preparation (SPEC 3): read a drawing, split it into background, skin, hair tones,
highlight and lines, and make the maps the losses compare renders with.

Colour mode clusters the drawing's colours: cel drawings are a few flat colours plus
anti-aliased blends, so the palette is found as the peaks of a Lab colour histogram (blends are
too spread out to peak), refined by a few k-means steps, and every pixel takes its nearest
palette colour. Each colour is then classified by where it lies (background touches the border,
skin fills the lower face inside the head box, lines are dark and thin) and how bright it is
(the highlight is the brightest hair colour). Line mode finds the regions the lines enclose.
Line pixels are given to the nearest region on either side, so boundaries fall mid-line, where
the renderer draws its outline.
"""

from __future__ import annotations

import warnings
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image
from scipy import ndimage
from skimage import color, filters, morphology, transform

from diffhair.camera import default_head_box
from diffhair.errors import DiffhairError

from .head import HEADS, cranium_box

#: Largest drawing side accepted (SPEC 6); larger drawings are refused, not silently shrunk.
MAX_SIDE = 8192
#: Largest side a fit works and writes its outputs at: larger drawings are downscaled to it (and
#: the fit says so), which bounds a fit's memory (docs/limits.md).
ANALYSIS_SIDE = 2048
FORMATS = {"PNG", "JPEG", "WEBP"}
BACKGROUND, SKIN, HAIR, HIGHLIGHT, LINE = range(5)
#: Gaussian pyramid levels the coarse-to-fine fit walks through (0 = full working resolution).
LEVELS = 3
#: Hair regions smaller than this share of the drawing are specks (JPEG ringing beside a line,
#: a stray blend colour), not hair: a cel drawing's hair is a few large regions...
SPECK_SHARE = 5e-4
#: ... unless they are flat: in colour mode a small region is a speck only if its median colour
#: lies farther than this (CIELAB units) from its palette colour. Strand tips cut off by the
#: face are small but flat (median ~1); ringing is not (4 to 11 in swept.jpg).
SPECK_BLUR = 2.5


def load_drawing(path: str | Path, max_side: int | None = None) -> np.ndarray:
    """The drawing as float RGB in [0, 1], transparency composited over white; with
    ``max_side``, downscaled (box filter, before conversion to floats) so that no side is longer."""
    with _checked_image(path) as img:
        img.load()
        w, h = img.size
        if max_side is not None and max(w, h) > max_side:
            k = max_side / max(w, h)
            size = (max(1, round(w * k)), max(1, round(h * k)))
            if img.mode in ("I;16", "I;16B", "I;16L", "I"):
                img = img.convert("I")
            elif img.mode not in ("F", "RGB", "RGBA", "L", "LA"):
                img = img.convert("RGBA")
            img = img.resize(size, Image.Resampling.BOX)
        return _to_rgb(img)


def drawing_size(path: str | Path) -> tuple[int, int]:
    """The drawing's (width, height), read from its header with the same checks as
    :func:`load_drawing` (no pixels decoded)."""
    with _checked_image(path) as img:
        return img.size


@contextmanager
def _checked_image(path: str | Path):
    """The opened image, closed however reading ends; every way reading can fail (no file, not
    an image, truncated, a header claiming too many pixels, an unsupported format, over the size
    limit) is a one-line DiffhairError naming the file."""
    path = Path(path)
    if not path.is_file():
        raise DiffhairError(f"{path}: no such file")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", Image.DecompressionBombWarning)
            with Image.open(path) as img:
                if img.format not in FORMATS:
                    raise DiffhairError(f"{path}: unsupported image format {img.format}; use PNG, JPEG or WebP")
                w, h = img.size
                if max(w, h) > MAX_SIDE:
                    raise DiffhairError(f"{path}: image is {w}x{h} pixels; the limit is {MAX_SIDE} px a side "
                                        f"(downscale it first)")
                yield img
    except DiffhairError:
        raise
    except (Image.DecompressionBombError, Image.DecompressionBombWarning) as e:  # before it is decoded
        raise DiffhairError(f"{path}: the image's header claims more pixels than is safe to decode ({e}); "
                            f"the limit is {MAX_SIDE} px a side") from None
    except (OSError, ValueError, SyntaxError) as e:
        raise DiffhairError(f"{path}: cannot read the image ({e})") from None


def _to_rgb(img: Image.Image) -> np.ndarray:
    """A decoded image as float RGB in [0, 1]: 16-bit and float gray scaled by their range,
    palette and gray through RGBA, transparency composited over white."""
    if img.mode in ("I;16", "I;16B", "I;16L", "I", "F"):  # 16-bit and float gray
        a = np.asarray(img, dtype=np.float64)
        top = 65535.0 if img.mode.startswith("I;16") or a.max() > 255 else 255.0
        g = np.clip(a / top, 0.0, 1.0)
        return np.repeat(g[..., None], 3, axis=2)
    rgba = np.asarray(img.convert("RGBA"), dtype=np.float64) / 255.0
    alpha = rgba[..., 3:]
    return rgba[..., :3] * alpha + (1.0 - alpha)


@dataclass
class Target:
    """A prepared drawing: full-resolution classes (for the report's metrics) and working-size
    maps (for the losses). Boxes and sizes are in pixels of their own resolution."""

    mode: str
    rgb: np.ndarray  # (H, W, 3) the drawing
    labels: np.ndarray  # (H, W) BACKGROUND/SKIN/HAIR/HIGHLIGHT/LINE, lines given to a region
    lines: np.ndarray  # (H, W) bool, line pixels
    head_box: tuple[float, float, float, float]  # the face
    cranium_box: tuple[float, float, float, float]  # what the head sphere's image fills (fit/head.py)
    tilt_deg: float  # the head's tilt in the image, clockwise
    palette: dict  # role -> list of RGB colours (hair tones dark to light)
    work_size: tuple[int, int]  # (w, h) working resolution
    maps: dict  # working-size float32 maps, see prepare_target

    @property
    def size(self) -> tuple[int, int]:
        return self.rgb.shape[1], self.rgb.shape[0]

    @property
    def hair(self) -> np.ndarray:
        return (self.labels == HAIR) | (self.labels == HIGHLIGHT)

    @property
    def highlight(self) -> np.ndarray:
        return self.labels == HIGHLIGHT

    def work_cranium_box(self) -> tuple[float, float, float, float]:
        sx, sy = self.work_size[0] / self.size[0], self.work_size[1] / self.size[1]
        x0, y0, x1, y1 = self.cranium_box
        return (x0 * sx, y0 * sy, x1 * sx, y1 * sy)


def _line_radius(h: int, w: int) -> int:
    return max(2, int(round(min(h, w) / 128)))


def _head_disc(box, h, w) -> np.ndarray:
    """Pixels inside the circle inscribed in the head box."""
    x0, y0, x1, y1 = box
    yy, xx = np.mgrid[0:h, 0:w]
    r = 0.5 * min(x1 - x0, y1 - y0)
    return (xx + 0.5 - 0.5 * (x0 + x1)) ** 2 + (yy + 0.5 - 0.5 * (y0 + y1)) ** 2 < r * r


def _face_probe(box, h, w) -> tuple[slice, slice]:
    """The lower middle of the head box: cheeks and chin, rarely covered by hair."""
    x0, y0, x1, y1 = box
    bw, bh = x1 - x0, y1 - y0
    ys = slice(int(np.clip(y0 + 0.6 * bh, 0, h - 1)), int(np.clip(y0 + 0.85 * bh, 1, h)))
    xs = slice(int(np.clip(x0 + 0.3 * bw, 0, w - 1)), int(np.clip(x0 + 0.7 * bw, 1, w)))
    return ys, xs


def palette_clusters(lab: np.ndarray, merge: float = 6.0, min_share: float = 0.0015,
                     iterations: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """Cluster Lab pixels around the peaks of their colour histogram. Returns (centres, index)."""
    flat = lab.reshape(-1, 3)
    q = np.round(flat / np.array([3.0, 4.0, 4.0])).astype(np.int64)
    # The histogram's bins as one integer each, in the order of their (L, a, b) rows: a sort of
    # integers where np.unique(axis=0) sorts rows, most of the time of preparing a drawing.
    q -= q.min(0)
    span = q.max(0) + 1
    _, inverse, counts = np.unique((q[:, 0] * span[1] + q[:, 1]) * span[2] + q[:, 2],
                                   return_inverse=True, return_counts=True)
    means = np.stack([np.bincount(inverse, flat[:, k]) for k in range(3)], 1) / counts[:, None]
    centres: list[np.ndarray] = []
    for k in np.argsort(-counts, kind="stable"):
        if counts[k] < min_share * len(flat):
            break
        if all(np.linalg.norm(means[k] - c) > merge for c in centres):
            centres.append(means[k])
    if not centres:
        centres = [flat.mean(0)]
    c = np.array(centres)
    for _ in range(iterations):  # k-means refinement from the peaks
        index = _nearest(flat, c)
        n = np.bincount(index, minlength=len(c))
        sums = np.stack([np.bincount(index, flat[:, k], minlength=len(c)) for k in range(3)], 1)
        c = np.where(n[:, None] > 0, sums / np.maximum(n, 1)[:, None], c)
    return c, _nearest(flat, c).reshape(lab.shape[:2])


def _nearest(x: np.ndarray, c: np.ndarray) -> np.ndarray:
    out = np.empty(len(x), np.int64)
    for a in range(0, len(x), 1 << 18):
        d = ((x[a:a + (1 << 18), None, :] - c[None]) ** 2).sum(-1)
        out[a:a + (1 << 18)] = d.argmin(1)
    return out


def _nearest_known(unknown: np.ndarray):
    """Index (iy, ix) of the nearest known pixel to every pixel."""
    _, (iy, ix) = ndimage.distance_transform_edt(unknown, return_indices=True)
    return iy, ix


def _fill_from_regions(values: np.ndarray, unknown: np.ndarray) -> np.ndarray:
    """Give each unknown (line) pixel the value of the nearest known pixel."""
    if not unknown.any() or unknown.all():
        return values
    return values[_nearest_known(unknown)]


def _hair_specks(labels: np.ndarray, off: np.ndarray | None = None) -> np.ndarray:
    """Pixels of hair (or highlight) regions smaller than :data:`SPECK_SHARE` of the drawing
    (and, given ``off``, each pixel's colour distance from its palette colour, not flat); they
    take the class of the nearest other region."""
    regions, n = ndimage.label((labels == HAIR) | (labels == HIGHLIGHT))
    small = np.bincount(regions.ravel(), minlength=n + 1) < SPECK_SHARE * labels.size
    small[0] = False
    if off is not None and small.any():
        which = np.nonzero(small)[0]
        small[which] = np.asarray(ndimage.median(off, regions, which)) > SPECK_BLUR
    return small[regions]


def _classify_color(rgb: np.ndarray, box, given_hair: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, dict]:
    h, w = rgb.shape[:2]
    lab = color.rgb2lab(rgb)
    centres, index = palette_clusters(lab)
    k = len(centres)
    border = np.concatenate([index[0], index[-1], index[:, 0], index[:, -1]])
    role = np.full(k, HAIR)
    backdrop = np.bincount(border, minlength=k).argmax()
    role[backdrop] = BACKGROUND
    # With a hair mask, a colour mostly inside it is the hair's, any other is not (background,
    # or the skin found below).
    inside = (np.bincount(index[given_hair], minlength=k) / np.maximum(np.bincount(index.ravel(), minlength=k), 1)
              if given_hair is not None else None)
    radius = _line_radius(h, w)
    extra_highlight: list[np.ndarray] = []
    for j in range(k):
        m = index == j
        if role[j] == BACKGROUND or centres[j, 0] > 50 or not m.any():
            continue
        kept = ndimage.binary_opening(m, morphology.disk(radius)).sum() / m.sum()
        if kept < 0.25:  # dark and thin: ink
            role[j] = LINE
    ys, xs = _face_probe(box, h, w)
    probe = np.bincount(index[ys, xs].ravel(), minlength=k).astype(float)
    probe[role != HAIR] = -1
    if inside is not None:
        probe[inside > 0.5] = -1
    if probe.max() > 0:
        role[probe.argmax()] = SKIN
    if (role == SKIN).any():
        # Shaded skin: other colours of the skin's hue that lie mostly on the head.
        j_skin = int(np.nonzero(role == SKIN)[0][0])
        on_head = _head_disc(box, h, w)
        for j in np.nonzero(role == HAIR)[0]:
            m = index == j
            ab = np.linalg.norm(centres[j, 1:] - centres[j_skin, 1:])
            if not (ab < 12 and m.any() and on_head[m].mean() > 0.6):
                continue
            ring = ndimage.binary_dilation(m, iterations=3) & ~m
            if (index[ring] == j_skin).mean() > 0.3:  # it borders the skin, not just hair
                role[j] = SKIN
    if inside is not None:
        role[(role == HAIR) & (inside <= 0.5)] = BACKGROUND
        role[(role == BACKGROUND) & (inside > 0.5)] = HAIR
    hair = np.nonzero(role == HAIR)[0]
    if len(hair) >= 2:
        area = np.array([(index == j).sum() for j in hair])
        main = hair[area.argmax()]
        bright = hair[np.argmax(centres[hair, 0])]
        if bright != main and centres[bright, 0] > centres[main, 0] + 10 and area[hair == bright][0] < 0.3 * area.sum():
            role[bright] = HIGHLIGHT
    lines = role[index] == LINE
    labels = role[index]
    # Anti-aliased rims (beside lines, and specks of a colour no bigger than a blend) take the
    # class of the nearest solid region.
    unsure = ndimage.binary_dilation(lines, morphology.disk(1))
    for j in range(k):
        m = index == j
        unsure |= m & ~ndimage.binary_opening(m, morphology.disk(1))
    labels = _fill_from_regions(labels, unsure)
    labels = _fill_from_regions(labels, _hair_specks(labels, np.linalg.norm(lab - centres[index], axis=-1)))
    # A highlight as light as the background shows as background enclosed by hair.
    if not (role == HIGHLIGHT).any():
        regions, n = ndimage.label(labels == BACKGROUND)
        edge = np.unique(np.concatenate([regions[0], regions[-1], regions[:, 0], regions[:, -1]]))
        for r in range(1, n + 1):
            if r in edge:
                continue
            m = regions == r
            ring = ndimage.binary_dilation(m, iterations=2) & ~m
            if (labels[ring] == HAIR).mean() > 0.5:
                labels[m] = HIGHLIGHT
                role_color = centres[np.bincount(index[m], minlength=k).argmax()]
                extra_highlight.append(role_color)
    if given_hair is not None:
        labels = _with_hair(labels, given_hair)
    rgb_of = color.lab2rgb(centres[None])[0]
    tones = sorted((j for j in range(k) if role[j] == HAIR), key=lambda j: centres[j, 0])
    palette = {
        "background": [rgb_of[j] for j in sorted(range(k), key=lambda j: j != backdrop) if role[j] == BACKGROUND],
        "skin": [rgb_of[j] for j in range(k) if role[j] == SKIN],
        "hair": [rgb_of[j] for j in tones],
        "hair_area": [float((index == j).sum()) for j in tones],
        "highlight": [rgb_of[j] for j in range(k) if role[j] == HIGHLIGHT]
        + [color.lab2rgb(c[None, None])[0, 0] for c in extra_highlight[:1]],
        "line": [rgb_of[j] for j in range(k) if role[j] == LINE],
    }
    flat = _fill_from_regions(rgb_of[index], unsure)  # the drawing with every pixel at its palette colour
    hair_px = labels == HAIR
    if tones and hair_px.any():
        # Every hair pixel's tone target is its own nearest hair tone: filled in, a soft or
        # airbrushed crown (thin dark bands that count as ink) took the background's or the face's.
        flat[hair_px] = rgb_of[np.asarray(tones)][_nearest(lab[hair_px], centres[tones])]
    skins = [j for j in range(k) if role[j] == SKIN]
    lit = max(skins, key=lambda j: centres[j, 0]) if skins else -1
    skin_lit = _fill_from_regions(index == lit, unsure) & (labels == SKIN)
    return labels, lines, palette | {"flat": flat, "skin_lit": skin_lit}


def _with_hair(labels: np.ndarray, hair: np.ndarray) -> np.ndarray:
    """Labels that agree with a given hair mask: hair where it says, and what is outside it
    no longer hair (background, the role of whatever is neither skin nor hair)."""
    labels = labels.copy()
    was = (labels == HAIR) | (labels == HIGHLIGHT)
    labels[hair & ~was] = HAIR
    labels[~hair & was] = BACKGROUND
    return labels


def _classify_lines(rgb: np.ndarray, box, given_hair: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, dict]:
    h, w = rgb.shape[:2]
    lum = color.rgb2gray(rgb)
    if lum.max() - lum.min() < 0.1:
        return np.full((h, w), BACKGROUND), np.zeros((h, w), bool), {}
    lines = lum < filters.threshold_otsu(lum)
    regions, n = ndimage.label(~lines)
    labels = np.full((h, w), HAIR)
    labels[lines] = LINE
    edge = np.unique(np.concatenate([regions[0], regions[-1], regions[:, 0], regions[:, -1]]))
    labels[np.isin(regions, edge[edge > 0])] = BACKGROUND
    ys, xs = _face_probe(box, h, w)
    probe = np.bincount(regions[ys, xs].ravel(), minlength=n + 1)
    probe[0] = 0
    probe[edge] = 0
    if probe.max() > 0:
        face = ndimage.binary_fill_holes(regions == probe.argmax()) & ~lines
        labels[face] = SKIN
    labels = _fill_from_regions(labels, lines)
    labels = _fill_from_regions(labels, _hair_specks(labels))
    if given_hair is not None:
        labels = _with_hair(labels, given_hair)
    gray = float(np.median(lum[~lines])) if (~lines).any() else 1.0
    return labels, lines, {"background": [np.full(3, gray)], "line": [np.zeros(3)], "hair": [], "skin": [],
                           "highlight": [], "flat": None, "skin_lit": None}


def pyramid(mask: np.ndarray, levels: int = LEVELS) -> list[np.ndarray]:
    """Gaussian pyramid of a working-size map, each level upsampled back to the working size:
    level 0 is the map, higher levels are ever coarser (blurred) versions of it."""
    h, w = mask.shape
    out = []
    for lv, small in enumerate(transform.pyramid_gaussian(mask, max_layer=levels - 1, downscale=2)):
        out.append(mask if lv == 0 else transform.resize(small, (h, w), order=1))
    return out


def prepare_target(rgb: np.ndarray, mode: str = "color", head_box=None, size: int = 256,
                   name: str = "drawing", hair: np.ndarray | None = None, lines: np.ndarray | None = None,
                   tilt_deg: float = 0.0, head: str = "face") -> Target:
    """Classify the drawing and build the working-size maps:

    ``hair`` (L, h, w) pyramid of the hair mask; ``highlight`` (L, h, w) likewise; ``lines`` line
    mask; ``line_dt`` distance to the nearest line pixel and ``hair_dt`` distance to the hair
    mask, in working pixels; ``tone`` (h, w, 3) the cel colour of the hair (zero elsewhere) and
    ``tone_mask`` where it applies (hair that is not highlight); ``skin_mask`` where the drawing
    shows skin and ``skin_lit`` where that skin has its lightest colour.

    ``hair`` (a mask from ``source.open_source``: segmented, the user's or a layer's) decides
    what is hair; the colours still come from the drawing. ``lines`` (a line layer) likewise.
    """
    if mode not in ("color", "lines"):
        raise DiffhairError(f"--mode {mode}: expected color or lines")
    if head not in HEADS:
        raise DiffhairError(f"--head {head}: expected one of {', '.join(HEADS)}")
    h, w = rgb.shape[:2]
    box = tuple(float(v) for v in (head_box if head_box is not None else default_head_box(w, h)))
    x0, y0, x1, y1 = box
    if not (0 <= x0 < x1 <= w and 0 <= y0 < y1 <= h) or min(x1 - x0, y1 - y0) < 8:
        raise DiffhairError(f"--head-box {','.join(f'{v:g}' for v in box)}: must lie inside the {w}x{h} "
                            f"drawing and be at least 8 px a side")
    given_lines = lines
    labels, lines, palette = (_classify_color if mode == "color" else _classify_lines)(rgb, box, hair)
    if given_lines is not None:
        lines = given_lines
    hair = (labels == HAIR) | (labels == HIGHLIGHT)
    if hair.sum() < 2e-3 * h * w:
        raise DiffhairError(f"{name}: no hair found in the drawing ({int(hair.sum())} pixels)")
    scale = size / max(h, w)
    ww, wh = max(16, int(round(w * scale))), max(16, int(round(h * scale)))
    shrink = lambda m: transform.resize(m.astype(np.float64), (wh, ww), order=1, anti_aliasing=True)  # noqa: E731
    hair_w = shrink(hair)
    high_w = shrink(labels == HIGHLIGHT)
    lines_w = shrink(lines)
    ink = lines_w > 0.25
    maps = {
        "hair": np.stack(pyramid(hair_w)),
        "highlight": np.stack(pyramid(high_w)),
        "lines": lines_w,
        "line_dt": ndimage.distance_transform_edt(~ink) if ink.any() else np.full((wh, ww), float(size)),
        "hair_dt": ndimage.distance_transform_edt(hair_w < 0.5),
    }
    if palette.get("flat") is not None:
        tone = transform.resize(palette["flat"], (wh, ww, 3), order=0, anti_aliasing=False)
        maps["tone"] = tone
        maps["tone_mask"] = shrink(labels == HAIR) > 0.99
        maps["skin_mask"] = shrink(labels == SKIN) > 0.99
        maps["skin_lit"] = shrink(palette["skin_lit"]) > 0.5
    else:
        maps["tone"] = np.zeros((wh, ww, 3))
        maps["tone_mask"] = maps["skin_mask"] = maps["skin_lit"] = np.zeros((wh, ww), bool)
    maps = {k: np.asarray(v, np.float32) for k, v in maps.items()}
    palette.pop("flat", None)
    palette.pop("skin_lit", None)
    if head == "cranium":  # the anime skull on the chin, turned by the face's tilt (fit/head.py)
        sphere, tilt = cranium_box(box, hair, tilt_deg), float(tilt_deg)
    else:  # the head sphere's image is the face box itself, upright
        sphere, tilt = box, 0.0
    return Target(mode, rgb, labels, lines, box, sphere, tilt, palette, (ww, wh), maps)
