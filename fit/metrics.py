"""Scores of a fit against a drawing's masks (SPEC 3), at the drawing's resolution."""

from __future__ import annotations

import numpy as np
from scipy import ndimage


def iou(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union of two boolean masks (1 when both are empty)."""
    a, b = np.asarray(a, bool), np.asarray(b, bool)
    union = np.sum(a | b)
    return float(np.sum(a & b) / union) if union else 1.0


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
