"""Finding the hair in line art (``segment --mode lines``).

Line art has no colours: the hair is the regions the lines enclose (gaps closed) that touch the
band above the face, and the regions beside them that lie round and above the face rather than
below it (the places in ``portrait.py``). It works at the drawing's full resolution: downscaled,
thin lines break and regions run together.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage
from skimage import color, filters, morphology, segmentation

from .portrait import below_chin, below_face, chest, seed_band
from .target import _fill_from_regions

#: The image's edge, drawn as a line this many pixels wide.
FRAME = 2
#: A lock's greatest half-thickness, in face widths: a region off the edge farther than this
#: from its lines somewhere is not hair (the hair strips that run off the edges of the tuning
#: drawings reach 0.08 to 0.19; the background pieces the edge's line cuts off, 0.2 to 0.6).
LOCK = 0.22


def _adjacent_pairs(labels: np.ndarray) -> np.ndarray:
    """Pairs of different labels that touch (4-neighbourhood), each once."""
    a = np.concatenate([labels[:, :-1].ravel(), labels[:-1].ravel()])
    b = np.concatenate([labels[:, 1:].ravel(), labels[1:].ravel()])
    cut = a != b
    return np.unique(np.sort(np.stack([a[cut], b[cut]], 1), axis=1), axis=0)


def segment_lines(rgb: np.ndarray, box) -> tuple[np.ndarray, np.ndarray]:
    """The hair mask of line art (float RGB, the face box in pixels) and the seed band: the
    regions the lines enclose (gaps of a pixel closed, the drawing's sides and bottom closed as a
    line), grown from those in the band over neighbouring regions (across a line), except the
    background (the region most on the border, and what the edge cuts off of it), the face and
    what it encloses (eyes, mouth), the body, and specks."""
    h, w = rgb.shape[:2]
    lum = color.rgb2gray(rgb)
    band = seed_band(box, (h, w))
    if lum.max() - lum.min() < 0.1 or min(h, w) <= 2 * FRAME + 1:  # blank, or too small to hold a region
        return np.zeros((h, w), bool), band
    # The image's sides and bottom are lines too: hair running off the drawing there (a twin
    # tail, a lock) is closed at the edge, not joined to the background along it where its
    # lines stop short of the edge. Not the top: spikes run off it, and so do the gaps between
    # them, which a line there would close into regions of their own.
    frame = np.zeros((h, w), bool)
    frame[-FRAME:] = True
    frame[:, :FRAME] = frame[:, -FRAME:] = True
    ink = ndimage.binary_closing((lum < filters.threshold_otsu(lum)) | frame, structure=morphology.disk(1)) | frame
    regions, n = ndimage.label(~ink)
    count = np.bincount(regions.ravel(), minlength=n + 1).astype(float)

    def share(where):
        return np.bincount(regions[where].ravel(), minlength=n + 1) / np.maximum(count, 1)

    rim = np.zeros((h, w), bool)
    rim[0] = rim[-FRAME - 1] = rim[:, FRAME] = rim[:, -FRAME - 1] = True
    on_rim = np.bincount(regions[rim].ravel(), minlength=n + 1)
    on_rim[0] = 0
    x0, y0, x1, y1 = box
    face = regions[int(np.clip(y0 + 0.7 * (y1 - y0), 0, h - 1)), int(np.clip(0.5 * (x0 + x1), 0, w - 1))]
    in_face = np.zeros(n + 1, bool)
    if face and not on_rim[face]:  # a face open to the border is the background: no face then
        in_face = share(ndimage.binary_fill_holes(ndimage.binary_dilation(regions == face, iterations=3))) > 0.9
    # The clothes: regions that reach the chest and lie all but wholly below the chin.
    worn = (share(chest(box, (h, w))) > 0) & (share(below_chin(box, (h, w))) > 0.95)
    # Off the sides or the bottom, wholly below the chin or thicker than a lock: the clothes, or
    # the background the edge's line cut off between them and the hair (hair off the edge, a tail
    # or a lock, comes down from beside the face, a strip between its two outlines). A crown that
    # is one region with side locks running off the bottom is thick and goes too (it went with the
    # background before the edge was a line).
    labels = np.arange(n + 1)
    thick = ndimage.maximum(ndimage.distance_transform_edt(regions > 0), regions, labels) > LOCK * (x1 - x0)
    low = ndimage.minimum(np.broadcast_to(np.arange(h)[:, None], (h, w)), regions, labels) >= y1
    off_edge = np.bincount(regions[ndimage.binary_dilation(frame) & ~frame].ravel(), minlength=n + 1) > 0
    hair = ~((labels == on_rim.argmax()) | in_face | (share(below_face(box, (h, w))) > 0.5)
             | worn | (off_edge & (low | thick)) | (count < 2e-4 * h * w) | (count > 0.4 * h * w))
    hair[0] = False
    # Regions across a line from each other are neighbours.
    pairs = _adjacent_pairs(segmentation.expand_labels(regions, distance=3))
    neighbours = [[] for _ in range(n + 1)]
    for a, b in pairs:
        neighbours[a].append(b)
        neighbours[b].append(a)
    grown = hair & (share(band) > 0)
    todo = list(np.nonzero(grown)[0])
    while todo:
        a = todo.pop()
        for b in neighbours[a]:
            if hair[b] and not grown[b]:
                grown[b] = True
                todo.append(b)
    mask = grown[regions]
    # Lines and specks (hatching, gaps) go to the nearest region.
    return _fill_from_regions(mask, (regions == 0) | (count[regions] < 2e-4 * h * w)), band
