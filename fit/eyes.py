"""Finding a face's pair of eyes in a skin-coloured region (in line art: a region the lines
enclose), for :mod:`~diffhair.fit.face`.

The eyes are two holes of about one size side by side in the region. They give the face's tilt,
its centre line and the row its width is read on; the chin is the lowest point of the region on
the centre line.

Line art's eyes are often rings left open where the fringe's points meet them, or lenses the
fringe touches, so no hole of the face: where no face is found, an eye is looked for as a blob
that the ink encloses (rays from it meet ink on nearly every side) below which the face runs on
to a chin.

In colour, an eye holds a pupil (or lashes) darker than the face, which specks of a headband or
of a wall's texture do not. An eye that the hair runs into (a spike's tip, a side lock, the arms
of glasses) is no hole of the region: it is found as a round blob of no skin mostly ringed by the
face, with a pupil in it.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage
from skimage import morphology

#: Anime proportions, used where the drawing hides a measure: eye centres lie about this share of
#: the face's width apart, and the chin about this many face widths below the eyes.
EYE_SPACING, EYES_TO_CHIN = 0.42, 0.45
#: An eye is at least EYE_AREA times the square of the eyes' spacing. Line art: the ring of an
#: eye is closed over gaps of EYE_CLOSE pixels, and at least EYE_INK of its hole, EYE_RIM pixels
#: in from its rim, is ink (an iris, a pupil, a highlight's ring).
EYE_CLOSE, EYE_AREA, EYE_INK, EYE_RIM = 3, 0.03, 0.1, 2
#: Line art's last try, for eyes that are no hole of the face (rings open where the fringe's
#: points meet them, lenses touching the fringe): an eye is a blob of no ink that at least
#: ENCLOSED_RAYS of RAYS rays from each of its pixels leave within a reach, tried at these
#: shares of the region's width, smallest first. The face runs on below such a pair to a chin,
#: and at most ABOVE_EYES of it lies above them (pockets of the hair over the neck do neither).
RAYS, ENCLOSED_RAYS, ENCLOSED_REACH, ABOVE_EYES = 16, 14, (0.1, 0.13, 0.16, 0.2), 0.45
#: Colour drawings: at most this share of an eye's rim lies outside the face (where a closing cut
#: it off the fringe).
OPEN_RIM = 0.1
#: Colour drawings whose eyes no closing cuts off the hair (a fringe spike's tip, a side lock or
#: the arms of glasses run into them): an eye (or a lens round it) is a round blob of no skin, at
#: most EYE_RADIUS of the region's width in radius, and at least RING_SKIN of a circle RING_OUT
#: times its radius round it is the face; its darkest tenth (a pupil, the lashes) is under
#: EYE_DARK of the face's median lightness (so is an eye's found as a hole: specks of a headband
#: or a wall's texture are not).
EYE_RADIUS, RING_SKIN, RING_OUT, EYE_DARK = 0.18, 0.5, 1.5, 0.7


def _side_by_side(dy: float, dx: float, width: float) -> bool:
    """Two eyes ``(dy, dx)`` apart: the line through them within 35 degrees of horizontal, apart
    by a fifth to four fifths of the region's width."""
    return abs(dy) <= 0.7 * abs(dx) and 0.2 * width < np.hypot(dx, dy) < 0.8 * width


def _specks(area: float, apart: float, least: float = EYE_AREA) -> bool:
    """Whether blobs of this area are too small to be eyes ``apart`` pixels apart (under
    ``least`` times the spacing squared): the tips of fringe spikes that a closing cut off the
    hair, the knots where outlines meet. The generator's eyes are 0.05 to 0.4 of the spacing
    squared, such specks under 0.022 (flat tuning seeds 0-39)."""
    return area < least * apart ** 2


def _face_sized(filled: np.ndarray, eyes) -> bool:
    """A face's area is a few times the square of its eyes' spacing (more with the neck, or
    with hair of the skin's colour)."""
    spacing = float(np.hypot(*(eyes[1] - eyes[0])))
    return 1.5 < filled.sum() / spacing ** 2 < 40


def _eye_pair(holes: np.ndarray, width: float, ink: np.ndarray | None = None, least: float = EYE_AREA):
    """The two holes most like a pair of eyes (similar areas, side by side: the line through them
    within 35 degrees of horizontal, apart by a fifth to four fifths of the region's width) and
    how eye-like they are (the smaller's area times the areas' ratio, in widths squared). Each
    is large for the space between them (:func:`_specks`, at ``least``).

    With the drawing's ``ink`` (line art), an eye must also hold an iris or a pupil (ink inside
    its rim). The gaps between fringe spikes and the knots of strand lines, which also leave
    pairs of holes, do not."""
    labels, n = ndimage.label(holes)
    if n < 2:
        return None
    area = np.bincount(labels.ravel(), minlength=n + 1)[1:].astype(float)
    if ink is not None:
        inside = ndimage.binary_erosion(holes, morphology.disk(EYE_RIM))  # the hole without its rim
        inner = np.bincount(labels[inside], minlength=n + 1)[1:]
        inked = np.bincount(labels[inside & ink], minlength=n + 1)[1:] / np.maximum(inner, 1)
    centres = np.array(ndimage.center_of_mass(holes, labels, range(1, n + 1)))  # (y, x)
    best, best_score = None, 0.0
    order = np.argsort(area)[::-1][:8]
    for i in order:
        for j in order:
            if j <= i or area[i] < 4 or area[j] < 4:
                continue
            dy, dx = centres[j] - centres[i]
            apart = np.hypot(dx, dy)
            ratio = min(area[i], area[j]) / max(area[i], area[j])
            if ratio < 0.33 or not _side_by_side(dy, dx, width):
                continue
            if _specks(min(area[i], area[j]), apart, least):
                continue
            if ink is not None and min(inked[i], inked[j]) < EYE_INK:
                continue
            score = ratio * min(area[i], area[j])
            if score > best_score:
                best, best_score = (centres[i], centres[j]), score
    if best is None:
        return None
    left, right = sorted(best, key=lambda c: c[1])
    return (left, right), best_score / width ** 2


def _holds_pupil(eye: np.ndarray, face_median: float) -> bool:
    """Whether an eye's pixels (their lightness) hold a pupil or lashes: their darkest tenth is
    under EYE_DARK of the face's median lightness. Specks of a headband or of a wall's texture,
    and bits of skin-coloured hair, hold none."""
    return eye.size > 0 and float(np.percentile(eye, 10)) < EYE_DARK * face_median


def _eye_sized(labels: np.ndarray, m: int, filled: np.ndarray) -> np.ndarray:
    """Which of the ``m`` labelled blobs are of an eye's size for the face ``filled`` (index 0,
    no blob, is not): a few hundredths of it, not the specks of a texture; round glasses'
    lenses, holes with the eyes inside, reach over an eighth of it each."""
    sizes = np.bincount(labels.ravel(), minlength=m + 1)
    keep = (sizes > 1e-3 * filled.sum()) & (sizes < 0.2 * filled.sum())
    keep[0] = False
    return keep


def region_eyes(region: np.ndarray, gap: int, width: int, ink: np.ndarray | None = None,
          lightness: np.ndarray | None = None):
    """The eye pair of a region (see _eye_pair) with holes closed off by ``gap`` pixels, and the
    filled region; None where none is found or the region is not a face's size for those eyes.
    In line art the ``ink`` says what an eye holds; in colour, the ``lightness`` over the region's
    box (a colour drawing's eye holds a pupil, :func:`_holds_pupil`)."""
    pad = np.pad(region, gap)
    closed = ndimage.binary_closing(pad, morphology.disk(gap))[gap:-gap, gap:-gap]
    filled = ndimage.binary_fill_holes(closed | region)
    holes = filled & ~region
    if ink is not None:
        # An eye drawn as a ring open at the bottom is a hole of ink only (its inside is the
        # face's): the ring closed and filled is the eye.
        holes = ndimage.binary_fill_holes(ndimage.binary_closing(holes, morphology.disk(EYE_CLOSE)))
    # Opened: the bridge of a pair of glasses does not join the eyes into one hole.
    holes = ndimage.binary_opening(holes, morphology.disk(min(gap, 3)))
    lab, m = ndimage.label(holes)
    keep = _eye_sized(lab, m, filled)
    if ink is None:
        # A colour drawing's eye is ringed by the face. A closing wide enough to cut an eye off
        # the fringe also closes off the hair between the roots of fringe spikes, and those
        # holes open at the top onto the hair outside.
        rim = ndimage.binary_dilation(holes) & ~holes
        near = ndimage.grey_dilation(lab, size=3)  # the hole each rim pixel lies beside
        outside = np.bincount(near[rim & ~filled], minlength=m + 1)
        keep &= outside <= OPEN_RIM * np.maximum(np.bincount(near[rim], minlength=m + 1), 1)
        face_median = float(np.median(lightness[region]))
        for i in np.nonzero(keep)[0]:
            keep[i] = _holds_pupil(lightness[lab == i], face_median)
    found = _eye_pair(keep[lab], width, ink)
    if found is None:
        return None
    eyes, score = found
    return (eyes, score, filled) if _face_sized(filled, eyes) else None


def ringed_eyes(region: np.ndarray, width: int, lightness: np.ndarray):
    """The eye pair of a colour drawing's region whose eyes run into the hair, as :func:`region_eyes`
    gives it (or None): each eye is the widest point of a blob of no skin (a peak of the
    distance to the region), ringed mostly by the region where a spike's tip or a lock meeting
    it takes only a sector of the ring; the hair's own mass and the spikes, attached to it along
    their roots, are ringed by hair, and bits of it between them (a highlight) have no pupil.
    The pair is two of about one radius, side by side. ``lightness`` is the drawing's, over the
    region's box."""
    pad = 2
    inside = np.pad(region, pad)
    dist = ndimage.distance_transform_edt(~inside)
    peaks = (dist == ndimage.maximum_filter(dist, size=5)) & (dist >= 3) & (dist <= EYE_RADIUS * width)
    angles = np.linspace(0.0, 2.0 * np.pi, 48, endpoint=False)
    face_median = float(np.median(lightness[region]))
    blobs = []  # (y, x, radius), widest first, one per blob
    for y, x in sorted(zip(*np.nonzero(peaks)), key=lambda p: -dist[p]):
        r = float(dist[y, x])
        ring = RING_OUT * r + 2.0
        ry = np.clip(np.round(y + ring * np.sin(angles)).astype(int), 0, inside.shape[0] - 1)
        rx = np.clip(np.round(x + ring * np.cos(angles)).astype(int), 0, inside.shape[1] - 1)
        if inside[ry, rx].mean() < RING_SKIN or any(np.hypot(y - b[0], x - b[1]) <= b[2] for b in blobs):
            continue
        y, x, k = y - pad, x - pad, int(r)
        y0, x0 = max(y - k, 0), max(x - k, 0)
        near = lightness[y0:y + k + 1, x0:x + k + 1]
        ys, xs = np.ogrid[y0:y0 + near.shape[0], x0:x0 + near.shape[1]]
        if _holds_pupil(near[(ys - y) ** 2 + (xs - x) ** 2 <= r * r], face_median):
            blobs.append((y, x, r))
    best, best_score = None, 0.0
    for i, a in enumerate(blobs):
        for b in blobs[i + 1:]:
            dy, dx = b[0] - a[0], b[1] - a[1]
            ratio = min(a[2], b[2]) / max(a[2], b[2])
            if (ratio < 0.6 or not _side_by_side(dy, dx, width)
                    or _specks(np.pi * min(a[2], b[2]) ** 2, np.hypot(dx, dy))):
                continue
            score = ratio * np.pi * min(a[2], b[2]) ** 2  # as _eye_pair's: an area, times the ratio
            if score > best_score:
                best, best_score = (np.array(a[:2], float), np.array(b[:2], float)), score
    if best is None:
        return None
    eyes = tuple(sorted(best, key=lambda c: c[1]))
    filled = ndimage.binary_fill_holes(region)
    return (eyes, best_score / width ** 2, filled) if _face_sized(filled, eyes) else None


def _ray_reach(ink: np.ndarray, reach: int) -> np.ndarray:
    """How far each pixel's RAYS rays (evenly round it) run before they meet ink: (RAYS, H, W),
    ``reach + 1`` where they meet none within ``reach`` pixels."""
    h, w = ink.shape
    pad = np.pad(ink, reach + 1)
    out = np.full((RAYS, h, w), reach + 1, np.int16)
    for k, angle in enumerate(np.linspace(0.0, 2.0 * np.pi, RAYS, endpoint=False)):
        for d in range(reach, 0, -1):  # nearest last: it overwrites
            y = reach + 1 + int(round(d * np.sin(angle)))
            x = reach + 1 + int(round(d * np.cos(angle)))
            out[k][pad[y:y + h, x:x + w]] = d
    return out


def enclosed_eyes(region: np.ndarray, width: int, ink: np.ndarray):
    """The eye pair of a line-art region as :func:`region_eyes` gives it (or None), each eye a blob of
    no ink (in the region or in a lens beside it) that ink encloses within a reach, tried from
    small to large; the face must run on below the pair to a chin, and lie mostly below it."""
    filled = ndimage.binary_fill_holes(region)
    ys, xs = np.nonzero(filled)
    rays = _ray_reach(ink, max(4, round(max(ENCLOSED_REACH) * width)))
    for share in ENCLOSED_REACH:
        enclosed = ((rays <= max(4, round(share * width))).sum(0) >= ENCLOSED_RAYS) & ~ink
        blobs = ndimage.binary_opening(enclosed, morphology.disk(2))
        labels, m = ndimage.label(blobs)
        # What the ink encloses within a reach is an eye's inside in part only (between the
        # lashes, the pupil), so its size says little (with EYE_AREA, 4 of 60 tuning faces lost).
        found = _eye_pair(_eye_sized(labels, m, filled)[labels], width, least=0.0)
        if found is None:
            continue
        eyes, score = found
        u, v, face_w = eye_frame(ys, xs, *eyes)
        below_to_a_chin = chin_depth(u, v, face_w) is not None and (v < 0).mean() <= ABOVE_EYES
        if below_to_a_chin and _face_sized(filled, eyes):
            return eyes, score, filled
    return None


def eye_frame(ys, xs, left, right):
    """Pixels ``ys, xs`` in the eyes' frame (u along the eye line, v down the centre line, the
    origin between the eyes), and the face's width that the eyes' spacing gives."""
    (ly, lx), (ry, rx) = left, right
    tilt = np.arctan2(ry - ly, rx - lx)
    dy, dx = ys - 0.5 * (ly + ry), xs - 0.5 * (lx + rx)
    c, s = np.cos(tilt), np.sin(tilt)
    return c * dx + s * dy, -s * dx + c * dy, float(np.hypot(ry - ly, rx - lx)) / EYE_SPACING


def chin_depth(u, v, face_w) -> float | None:
    """How far below the eyes the region ends on its centre line (the chin), or None where that
    is no chin: the region runs on (the neck, with no line under the chin) or stops short."""
    column = (np.abs(u) < 0.12 * face_w) & (v > 0)
    chin = float(v[column].max()) if column.any() else 0.0
    return chin if 0.3 * face_w < chin < 0.58 * face_w else None
