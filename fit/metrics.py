"""Scores of a fit against a drawing's masks (SPEC 3), at the drawing's resolution."""

from __future__ import annotations

import numpy as np
from scipy import ndimage


def iou(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union of two boolean masks (1 when both are empty)."""
    a, b = np.asarray(a, bool), np.asarray(b, bool)
    union = np.sum(a | b)
    return float(np.sum(a & b) / union) if union else 1.0


def box_iou(a, b) -> float:
    """Intersection over union of two boxes ``(x0, y0, x1, y1)``."""
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    area = lambda r: (r[2] - r[0]) * (r[3] - r[1])  # noqa: E731
    return float(inter / (area(a) + area(b) - inter))


def boundary(mask: np.ndarray) -> np.ndarray:
    """Pixels of a mask that touch a pixel outside it (4-neighbourhood)."""
    mask = np.asarray(mask, bool)
    return mask & ~ndimage.binary_erosion(mask, border_value=0)


def chamfer(a: np.ndarray, b: np.ndarray) -> float:
    """Symmetric mean distance (pixels) between two sets of pixels: the mean over ``a`` of the
    distance to the nearest pixel of ``b``, and the other way round, averaged. Infinite when
    exactly one set is empty."""
    a, b = np.asarray(a, bool), np.asarray(b, bool)
    if not a.any() and not b.any():
        return 0.0
    if not a.any() or not b.any():
        return float("inf")
    to_b = ndimage.distance_transform_edt(~b)
    to_a = ndimage.distance_transform_edt(~a)
    return float(0.5 * (to_b[a].mean() + to_a[b].mean()))


def silhouette_chamfer(rendered: np.ndarray, drawn: np.ndarray) -> float:
    """Chamfer distance between the boundaries of two hair masks."""
    return chamfer(boundary(rendered), boundary(drawn))


def score(coverage: np.ndarray, ink: np.ndarray, highlight: np.ndarray, hair_mask: np.ndarray,
          line_mask: np.ndarray, highlight_mask: np.ndarray) -> dict:
    """The report's metrics of rendered layers (floats in [0, 1]) against masks."""
    hair = coverage > 0.5
    return {
        "hair_iou": iou(hair, hair_mask),
        "silhouette_chamfer_px": silhouette_chamfer(hair, hair_mask),
        "outline_chamfer_px": chamfer(ink > 0.5, line_mask),
        "highlight_iou": iou(highlight > 0.5, highlight_mask),
    }


def bead_count(outline: np.ndarray, smallest: int = 3, largest: int = 60, roundness: float = 2.5) -> int:
    """Beads in an outline layer: small, round non-ink regions enclosed by ink (``smallest`` to
    ``largest`` pixels, major over minor axis under ``roundness``, not touching the image's
    edge). A strand drawn as a chain of discs that stop overlapping is outlined as a string of
    them; the thin slivers of a tapering tip are not round and do not count."""
    from skimage.measure import label, regionprops

    free = np.asarray(outline) < 0.5
    h, w = free.shape
    n = 0
    for region in regionprops(label(free, connectivity=1)):
        y0, x0, y1, x1 = region.bbox
        if y0 == 0 or x0 == 0 or y1 == h or x1 == w or not smallest <= region.area <= largest:
            continue
        if region.axis_major_length < roundness * max(region.axis_minor_length, 1e-6):
            n += 1
    return n


def curve_bend(curve: np.ndarray, least: int = 8) -> float:
    """How far the pixels of each connected curve in a mask (8-connected, at least ``least``
    pixels) stray from the straight line fitted through them (total least squares): the RMS
    distance in pixels, the largest over the curves (0 when there are none). A tone boundary
    across a lock (N.L is constant across one) runs straight across it; following the edge of a
    round billboard it bows by the billboard's radius. Pixel steps alone score about 0.3."""
    from skimage.measure import label

    labels = label(np.asarray(curve, bool), connectivity=2)
    worst = 0.0
    for k in range(1, labels.max() + 1):
        pts = np.argwhere(labels == k).astype(np.float64)
        if len(pts) < least:
            continue
        pts -= pts.mean(axis=0)
        _, _, axes = np.linalg.svd(pts, full_matrices=False)
        worst = max(worst, float(np.sqrt(np.mean((pts @ axes[1]) ** 2))))
    return worst
