"""Where things lie in a portrait, measured from its face box (``x0, y0, x1, y1`` in pixels:
cheek to cheek, a face width up from the chin; see ``face.py``).

The segmentation (``segment.py``, ``segment_lines.py``) reads these places as priors: the band
round the top of the face is where the hair's colours are learnt, the lower middle of the face
is skin, the neck and chest below the chin are seldom hair, and the drawing's border is mostly
background. Each function returns a boolean mask of the given ``shape`` (height, width).
"""

from __future__ import annotations

import numpy as np

from .target import _face_probe

#: The seed band round the top of the face box, as fractions of the box's width.
BAND_ABOVE, BAND_BELOW, BAND_HALF_WIDTH = 0.12, 0.1, 0.25
#: Below the chin by BODY_DROP face widths, within BODY_HALF_WIDTH of the centre line, is the body.
BODY_DROP, BODY_HALF_WIDTH = 0.15, 0.3
#: The chest: a column this many face widths either side of the centre line, from CHEST_TOP to
#: CHEST_BOTTOM face widths below the chin.
CHEST_HALF_WIDTH, CHEST_TOP, CHEST_BOTTOM = 0.1, 0.5, 1.0


def _grid(shape):
    yy, xx = np.mgrid[0:shape[0], 0:shape[1]]
    return yy + 0.5, xx + 0.5


def seed_band(box, shape) -> np.ndarray:
    """The band round the top of the face box (the forehead, under the fringe)."""
    x0, y0, x1, y1 = box
    f = x1 - x0
    yy, xx = _grid(shape)
    return ((yy - 0.5 >= y0 - BAND_ABOVE * f) & (yy - 0.5 <= y0 + BAND_BELOW * f)
            & (np.abs(xx - 0.5 * (x0 + x1)) <= BAND_HALF_WIDTH * f))


def below_face(box, shape) -> np.ndarray:
    """The neck and chest: below the chin, within BODY_HALF_WIDTH face widths of the face's
    centre line (widening downwards), where anime hair seldom is and dark clothes often are."""
    x0, y0, x1, y1 = box
    f = x1 - x0
    yy, xx = _grid(shape)
    depth = (yy - (y1 + BODY_DROP * f)) / f
    return (depth > 0) & (np.abs(xx - 0.5 * (x0 + x1)) < f * (BODY_HALF_WIDTH + 0.2 * depth))


def chest(box, shape) -> np.ndarray:
    """A narrow column under the neck: the chest, seldom covered by hair in a portrait."""
    x0, y0, x1, y1 = box
    f = x1 - x0
    yy, xx = _grid(shape)
    yy = yy - 0.5
    return ((yy > y1 + CHEST_TOP * f) & (yy < y1 + CHEST_BOTTOM * f)
            & (np.abs(xx - 0.5 * (x0 + x1)) < CHEST_HALF_WIDTH * f))


def under_chin_column(box, shape) -> np.ndarray:
    """A narrow column just under the chin, where a neck shows (``segment.head_drawn_alone``)."""
    x0, y0, x1, y1 = box
    f = x1 - x0
    yy, xx = _grid(shape)
    return (yy > y1 + 0.05 * f) & (yy < y1 + 0.3 * f) & (np.abs(xx - 0.5 * (x0 + x1)) < 0.1 * f)


def below_chin(box, shape) -> np.ndarray:
    """The rows at and below the face box's bottom."""
    return np.broadcast_to((np.arange(shape[0]) >= box[3])[:, None], shape)


def face_box(box, shape) -> np.ndarray:
    """The pixels whose centres lie inside the face box."""
    yy, xx = _grid(shape)
    return (xx >= box[0]) & (xx < box[2]) & (yy >= box[1]) & (yy < box[3])


def lower_face(box, shape) -> np.ndarray:
    """The lower middle of the face box (cheeks and chin, rarely covered by hair)."""
    m = np.zeros(shape, bool)
    m[_face_probe(box, *shape)] = True
    return m


def border_ring(shape) -> np.ndarray:
    """A ring along the drawing's border, 2 % of its longer side wide."""
    ring = np.zeros(shape, bool)
    r = max(2, round(0.02 * max(shape)))
    ring[:r] = ring[-r:] = True
    ring[:, :r] = ring[:, -r:] = True
    return ring
