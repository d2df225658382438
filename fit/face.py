"""Finding the face in a drawing when no ``--head-box`` is given.

The head box means the *face* (cheek to cheek, a face width up from the chin), not the skull:
anime faces are small under a large mass of hair, and everything that reads the box (the seed
band of ``segment``, the default framing of the head) assumes that.

The face is the skin-coloured region (in line art: the region the lines enclose) with a pair
of eyes in it (:mod:`~diffhair.fit.eyes`). In colour, a ground of the skin's colours is one
region with the face: it is cut along the drawing's colour edges; and where no face is found,
every region is cut so, and looked at again (skin-coloured hair with no line round the face).
Where no region has eyes, a colour drawing may show a face drawn without features (the
docs/drawings kind): the skin-coloured region of a face's shape that the hair frames. Where
neither is found, the caller falls back to the default framing.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from skimage import color, filters, morphology

from .eyes import EYE_SPACING, EYES_TO_CHIN, chin_depth, enclosed_eyes, eye_frame, region_eyes, ringed_eyes

#: Regions smaller than this share of the drawing are not a face.
MIN_FACE_SHARE = 0.004
#: The closings that cut eyes off the fringe: a few pixels, then these multiples of GAP_SHARE of
#: the region's width. In colour drawings the fringe often meets an eye along its whole lash line,
#: which only the wider one cuts; in line art it found wrong pairs (3 of 60 tuning drawings).
GAP_SHARE = 0.04
GAP_STEPS = {"color": (1, 2), "lines": (1,)}
#: A face is at most this many times as wide as its region (its eyes' spacing says how wide).
FACE_WIDER = 1.4
#: The Sobel magnitude (of RGB in 0-1) of the colour edges that part a face from a ground of its
#: colours.
EDGE = 0.03
#: Faces drawn without features (no region has eyes): the face is a region of skin off the
#: drawing's border, FEATURELESS_ASPECT tall for its width (the fringe covers its top), at least
#: FEATURELESS_SOLID of its convex hull (a fringe's points notch it), and at most FEATURELESS_OPEN
#: of a ring round its upper half is the open ground (pixels within GROUND_DE of the border's
#: colour, joined to the border). It is skin throughout (at least FEATURELESS_SKIN of it with its
#: holes filled), and at most FEATURELESS_LOW_NOTCHES of what its hull adds lies in its lower half
#: (the face's notches, where the fringe's points cut in, are at its top; on the flat kind's tuning
#: seeds, faces had 0.03 to 0.04 there, a hair mass over them 0.9, other regions 0.5 or so).
FEATURELESS_ASPECT, FEATURELESS_SOLID, FEATURELESS_OPEN = (0.45, 1.4), 0.75, 0.25
FEATURELESS_SKIN, FEATURELESS_LOW_NOTCHES = 0.8, 0.35
GROUND_DE = 8.0
#: Its width is its widest row's, or where side locks hang over its cheeks, the diameter of the
#: circle through its jaw, up to JAW_WIDER times that row (a round face; a pointed chin's circle is
#: narrower than the face, and the row is kept).
JAW_WIDER = 1.5


@dataclass
class Face:
    box: tuple[float, float, float, float]  # x0, y0, x1, y1 in pixels, the head box's meaning
    tilt_deg: float  # of the eye line, image plane, clockwise positive (y down)
    eyes: tuple[tuple[float, float], tuple[float, float]] | None  # None: a face drawn without them


def _skin(rgb: np.ndarray, mode: str) -> np.ndarray:
    """Pixels that may belong to the face: light, warm and weakly saturated colours (any skin
    tone of cel art), or in line art anything that is not ink."""
    if mode == "lines":
        lum = color.rgb2gray(rgb)
        return lum > filters.threshold_otsu(lum) if np.ptp(lum) > 0.1 else np.zeros(lum.shape, bool)
    lab = color.rgb2lab(filters.gaussian(rgb, sigma=0.7, channel_axis=-1))
    chroma = np.hypot(lab[..., 1], lab[..., 2])
    hue = np.degrees(np.arctan2(lab[..., 2], lab[..., 1]))
    return (lab[..., 0] > 50) & (chroma > 4) & (chroma < 45) & (hue > 15) & (hue < 85)

def _sides_touched(regions: np.ndarray, n: int) -> np.ndarray:
    """How many of the drawing's four sides each of the ``n`` labelled regions touches (index 0
    too: the pixels of no region)."""
    sides = np.zeros(n + 1, int)
    for edge in (regions[0], regions[-1], regions[:, 0], regions[:, -1]):
        sides[np.unique(edge)] += 1
    return sides


def _region_sizes(regions: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Each labelled region's area, and whether it is the ground: round three sides of the
    drawing or more, or too large for a face (label 0, no region, is neither)."""
    area = np.bincount(regions.ravel(), minlength=n + 1)
    ground = (_sides_touched(regions, n) >= 3) | (area > 0.4 * regions.size)
    ground[0] = False
    return area, ground


def _colour_edges(rgb: np.ndarray) -> np.ndarray:
    """Pixels where the colour steps: the largest of the channels' Sobel magnitudes over EDGE."""
    smooth = filters.gaussian(rgb, sigma=0.7, channel_axis=-1)
    return np.max([filters.sobel(smooth[..., c]) for c in range(3)], axis=0) > EDGE


def find_face(rgb: np.ndarray, mode: str = "color") -> Face | None:
    """The face of a drawing (float RGB): the region with a pair of eyes, else a face drawn
    without features (:func:`_featureless_face`); None where neither is found."""
    skin = _skin(rgb, mode)
    if mode == "lines":
        return _face_among(rgb, mode, skin) or _face_among(rgb, mode, skin, enclosed=True)
    edges = _colour_edges(rgb)
    # Hair of the skin's colours drawn with no line between it and the face is one region with
    # it, too wide for the eyes' spacing: where no face is found, every region is cut along the
    # colour edges (not at first: that cuts faces along their shading, and lost 53 of the 227
    # tuning faces).
    return (_face_among(rgb, mode, skin, edges) or _face_among(rgb, mode, skin & ~edges)
            or _featureless_face(rgb, skin))


def _face_among(rgb: np.ndarray, mode: str, skin: np.ndarray, edges: np.ndarray | None = None,
                enclosed: bool = False) -> Face | None:
    """The face of :func:`find_face` among the regions of ``skin`` (``enclosed``: line art's
    last try, eyes as blobs the ink encloses)."""
    h, w = rgb.shape[:2]
    regions, n = ndimage.label(skin)
    if n == 0:
        return None
    area, ground = _region_sizes(regions, n)
    if edges is not None and ground.any():
        # A ground of the skin's colours runs into the face where no line parts them, but the
        # colour still steps there: the ground's regions are cut along their colour edges.
        skin = skin & ~(ground[regions] & edges)
        regions, n = ndimage.label(skin)
        area, ground = _region_sizes(regions, n)
    small = max(2, round(0.006 * max(h, w)))
    boxes, gray = ndimage.find_objects(regions), color.rgb2gray(rgb)
    best = None
    # The largest regions, a dozen of them: in line art twin tails, ribbons and collars cut the
    # drawing into many, and the face can be the seventh.
    for r in np.argsort(area[1:])[::-1][:12] + 1:
        # A face is a region of some size that is not the ground.
        if area[r] < MIN_FACE_SHARE * h * w or ground[r]:
            continue
        sl = boxes[r - 1]
        region = regions[sl] == r
        width = sl[1].stop - sl[1].start
        ink, lightness = ~skin[sl], gray[sl]
        found = enclosed_eyes(region, width, ink) if enclosed else None
        # An eye touching the fringe or a lock is not a hole of the region: a closing of a few
        # pixels, then of a few hundredths of the region's width, cuts it off.
        for gap in () if enclosed else sorted({small, *(max(small, round(k * GAP_SHARE * width))
                                                        for k in GAP_STEPS[mode])}):
            found = (region_eyes(region, gap, width, ink) if mode == "lines"
                     else region_eyes(region, gap, width, lightness=lightness))
            if found is not None:
                break
        if found is None and mode == "color":
            found = ringed_eyes(region, width, lightness)
        if found is None:
            continue
        eyes, score, filled = found
        # The face the eyes' spacing gives is not far wider than the region: holes in hair of
        # the skin's colours far apart are no eyes (flat tuning seeds 33 and 35: 1.45 and 1.64
        # times; true faces of colour tuning seeds 0-59 up to 1.26).
        if np.hypot(*(eyes[1] - eyes[0])) / EYE_SPACING > FACE_WIDER * np.ptp(np.nonzero(filled.any(axis=0))[0]):
            continue
        offset = np.array([sl[0].start, sl[1].start], float)
        if best is None or score > best[0]:
            best = (score, filled, offset, eyes[0] + offset, eyes[1] + offset)
    if best is None:
        return None
    _, filled, offset, left, right = best
    (ly, lx), (ry, rx) = left, right
    tilt = float(np.arctan2(ry - ly, rx - lx))
    mid = 0.5 * (left + right)
    ys, xs = np.nonzero(filled)
    # The width seen at the eyes is narrowed by hair over the cheeks and widened by ears (or by
    # skin-coloured hair): the eyes' spacing says more.
    u, v, face_w = eye_frame(ys + offset[0], xs + offset[1], left, right)
    if face_w < 16:  # a pair of specks, not eyes
        return None
    chin = chin_depth(u, v, face_w)
    if chin is None:
        chin = EYES_TO_CHIN * face_w
    c, s = np.cos(tilt), np.sin(tilt)
    cu, cv = 0.0, chin - 0.5 * face_w
    cx, cy = mid[1] + c * cu - s * cv, mid[0] + s * cu + c * cv
    return Face(_square_box(cx, cy, face_w, w, h), float(np.degrees(tilt)),
                ((float(lx), float(ly)), (float(rx), float(ry))))


def _square_box(cx: float, cy: float, side: float, w: int, h: int) -> tuple[float, float, float, float]:
    """The face's box about (cx, cy), kept square (the camera reads a square as a sphere): moved
    inside the drawing, or where the face is larger than the drawing, the drawing's largest square."""
    side = min(side, float(w), float(h))
    x0 = float(np.clip(cx - 0.5 * side, 0.0, w - side))
    y0 = float(np.clip(cy - 0.5 * side, 0.0, h - side))
    return (x0, y0, x0 + side, y0 + side)


def _open_ground(rgb: np.ndarray) -> np.ndarray:
    """The drawing's open ground: pixels of the colour most of its border has (within GROUND_DE
    in CIELAB) joined to the border through such pixels. An outline parts it from hair or a face
    of the same colour."""
    lab = color.rgb2lab(rgb)
    rim = np.concatenate([lab[0], lab[-1], lab[:, 0], lab[:, -1]])
    like = np.linalg.norm(lab - np.median(rim, axis=0), axis=-1) < GROUND_DE
    labels, n = ndimage.label(like)
    on_border = _sides_touched(labels, n) > 0
    on_border[0] = False
    return on_border[labels]


def _featureless_face(rgb: np.ndarray, skin: np.ndarray) -> Face | None:
    """A face drawn without features (the docs/drawings kind), upright: the largest region of
    ``skin`` of a face's size that stays off the drawing's border, where it is of a face's shape
    and framed as one (:func:`_face_shaped`); the next where the largest is a mass of hair of the
    skin's colours over it, or a lock of it far taller or wider than a face. A region of a face's
    proportions that is no face (a face run into hair of its colours, with a hand beside it)
    means no face is found. Its width is the widest row's, its chin its lowest point near that
    row's middle."""
    h, w = skin.shape
    regions, n = ndimage.label(skin)
    if n == 0:
        return None
    area, ground = _region_sizes(regions, n)
    on_border = _sides_touched(regions, n) > 0
    boxes, open_ground, best = ndimage.find_objects(regions), _open_ground(rgb), None
    for r in np.argsort(area[1:])[::-1][:12] + 1:
        if area[r] < MIN_FACE_SHARE * h * w or ground[r] or on_border[r]:
            continue
        sl = boxes[r - 1]
        filled = ndimage.binary_fill_holes(regions[sl] == r)
        seen = _face_shaped(filled, area[r], sl, open_ground)
        if seen in ("hair over a face", "a lock"):
            continue
        if seen == "face":
            best = (filled, sl)
        break
    if best is None:
        return None
    filled, sl = best
    widest = int(np.argmax(filled.sum(axis=1)))
    xs = np.nonzero(filled[widest])[0]
    side = float(xs[-1] - xs[0] + 1)
    cx = 0.5 * (xs[0] + xs[-1])
    centre = np.abs(np.arange(filled.shape[1]) - cx) < 0.12 * side
    chin = float(np.nonzero(filled[:, centre].any(axis=1))[0].max() + 1)
    jaw = _jaw_circle(filled, widest)
    if jaw is not None and side < 2.0 * jaw[1] <= JAW_WIDER * side:
        cx, side = jaw[0], 2.0 * jaw[1]  # side locks over the cheeks: the jaw shows the face wider
    cx, chin = cx + sl[1].start + 0.5, chin + sl[0].start
    return Face(_square_box(cx, chin - 0.5 * side, side, w, h), 0.0, None)


def _jaw_circle(filled: np.ndarray, widest: int) -> tuple[float, float] | None:
    """The centre column and radius of the circle (least squares) through a face region's jaw:
    the lowest pixel of each column that reaches below its widest row ``widest``. None where too
    few columns do."""
    cols = np.nonzero(filled[widest + 1:].any(axis=0))[0]
    if len(cols) < 8:
        return None
    x = cols.astype(np.float64)
    y = (filled.shape[0] - 1 - np.argmax(filled[::-1, cols], axis=0)).astype(np.float64)
    # x^2 + y^2 + d x + e y + f = 0, linear in (d, e, f)
    (d, e, f), *_ = np.linalg.lstsq(np.stack([x, y, np.ones_like(x)], 1), -(x * x + y * y), rcond=None)
    r2 = 0.25 * (d * d + e * e) - f
    return (-0.5 * d, float(np.sqrt(r2))) if r2 > 0 else None


def _face_shaped(filled: np.ndarray, area: int, sl: tuple[slice, slice], open_ground: np.ndarray) -> str:
    """Whether a region (``filled``: its holes filled, over its box ``sl`` in the drawing; ``area``
    its own pixels) is a featureless face ("face"), a mass of hair over one ("hair over a face"),
    far taller or wider than a face ("a lock": twin tails, long hair, a band of the skin's
    colours) or of a face's proportions but no face ("other")."""
    tall, wide = filled.shape
    if not FEATURELESS_ASPECT[0] <= tall / wide <= FEATURELESS_ASPECT[1]:
        return "a lock"
    if area < FEATURELESS_SKIN * filled.sum():  # a ring of skin round something else
        return "other"
    hull = morphology.convex_hull_image(filled)
    if filled.sum() < FEATURELESS_SOLID * hull.sum():
        return "other"
    # What the hull adds is the notches of a fringe's points in the top of a face; a hair mass
    # (of the skin's colours) over a face has them at its bottom, between the points.
    notches = hull & ~filled
    if notches.sum() > 0.02 * hull.sum() and notches[tall // 2:].sum() > FEATURELESS_LOW_NOTCHES * notches.sum():
        return "hair over a face"
    # The hair is over the face: little of a ring round its upper half is the open ground.
    h, w = open_ground.shape
    k = max(2, round(0.06 * wide))
    y0, x0 = max(sl[0].start - k, 0), max(sl[1].start - k, 0)
    pad = np.zeros((min(sl[0].stop + k, h) - y0, min(sl[1].stop + k, w) - x0), bool)
    oy, ox = sl[0].start - y0, sl[1].start - x0
    pad[oy:oy + tall, ox:ox + wide] = filled
    ring = ndimage.binary_dilation(pad, morphology.disk(k)) & ~pad
    ring[oy + tall // 2:] = False
    framed = ring.any() and open_ground[y0:y0 + pad.shape[0], x0:x0 + pad.shape[1]][ring].mean() <= FEATURELESS_OPEN
    return "face" if framed else "other"
