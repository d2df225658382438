"""What a fit (or ``diffhair segment``) starts from: the drawing's pixels, its face box and its
hair mask, each from the best source there is.

    pixels:    a PNG/JPEG/WebP drawing, or the composite of a layered PSD/OpenRaster file
    face box:  --head-box, else the face found in the drawing (face.py), else the default framing
    hair mask: --hair-mask, else the hair layers of a layered file, else segment.py

Drawings over ``max_side`` are worked on downscaled; boxes and masks are scaled with them.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image
from skimage import transform

from diffhair.camera import default_head_box
from diffhair.errors import DiffhairError

from .face import find_face
from .layered import canvas_size, is_layered, read_layered
from .metrics import box_iou
from .segment import boundary_confidence, segment
from .target import ANALYSIS_SIDE, MAX_SIDE, _checked_image, drawing_size, load_drawing

#: Below this share of the hair boundary on strong edges, a fit says to check the mask.
LOW_CONFIDENCE = 0.6


@dataclass
class Source:
    rgb: np.ndarray  # (h, w, 3) float, at the working side (the drawing's size unless over max_side)
    full_size: tuple[int, int]  # the drawing's (w, h)
    head_box: tuple[float, float, float, float]  # pixels of ``rgb``
    box_source: str  # given, found or default
    tilt_deg: float  # the found face's tilt in the image, clockwise (its eyes'); 0 for a given box (face_tilt)
    hair: np.ndarray  # (h, w) bool
    hair_source: str  # segmentation, mask FILE or layers NAMES
    confidence: float  # share of the hair boundary on a strong edge of the drawing
    lines: np.ndarray | None  # (h, w) bool from a line layer, else None

    @property
    def scale(self) -> float:
        return self.rgb.shape[1] / self.full_size[0]


def source_size(path: str | Path) -> tuple[int, int]:
    """The (width, height) of a drawing or a layered file, without decoding its pixels."""
    return canvas_size(path) if is_layered(path) else drawing_size(path)


def load_mask(path: str | Path, size: tuple[int, int]) -> np.ndarray:
    """A user's hair mask: 8-bit grey or 1-bit, the drawing's ``size``, white (over half) = hair."""
    with _checked_image(path) as img:
        if img.mode not in ("L", "1"):
            raise DiffhairError(f"{path}: the mask is mode {img.mode}; expected an 8-bit grey (L) or 1-bit "
                                f"image, white = hair")
        if img.size != tuple(size):
            raise DiffhairError(f"{path}: the mask is {img.size[0]}x{img.size[1]} pixels; the drawing is "
                                f"{size[0]}x{size[1]}")
        mask = np.asarray(img.convert("L")) > 127
    if not mask.any():
        raise DiffhairError(f"{path}: the mask has no white pixels (white = hair)")
    return mask


def open_source(drawing: str | Path, mode: str = "color", head_box=None, hair_mask: str | Path | None = None,
                hair_layers: list[str] | None = None, max_side: int = ANALYSIS_SIDE, log=print) -> Source:
    """Read ``drawing`` and settle its face box (``head_box`` in the drawing's pixels, or found)
    and its hair mask; ``log`` gets a line for each choice a user may want to override."""
    drawing = Path(drawing)
    lines = layer_hair = None
    if is_layered(drawing):
        # Without named hair layers (or with a mask handed in) the composite is segmented.
        lay = read_layered(drawing, hair_layers, MAX_SIDE, need_hair=bool(hair_layers))
        rgb, full = lay.rgb, (lay.rgb.shape[1], lay.rgb.shape[0])
        layer_hair, lines = lay.hair, lay.lines
        layer_names = ", ".join(lay.hair_layers)
        if layer_hair is None and hair_mask is None:
            log(f"warning: {drawing.name} has no layer named for hair; finding the hair in its composite "
                f"(--hair-layer NAME names the hair layers)")
        scale = min(1.0, max_side / max(full))
        if scale < 1.0:
            size = (max(1, round(full[1] * scale)), max(1, round(full[0] * scale)))
            rgb = transform.resize(rgb, size + (3,), order=1, anti_aliasing=True)
            layer_hair = None if layer_hair is None else _resized(layer_hair, size)
            # Thin strokes fade when shrunk: a line pixel is one a fifth covered by ink.
            lines = None if lines is None else _resized(lines, size, 0.2)
    else:
        if hair_layers:
            raise DiffhairError(f"--hair-layer: {drawing} has no layers (it takes a .psd or .ora file)")
        full = drawing_size(drawing)
        rgb = load_drawing(drawing, max_side)
    h, w = rgb.shape[:2]
    scale = w / full[0]
    tilt = 0.0
    if head_box is not None:
        box, box_source = tuple(float(v) * scale for v in head_box), "given"
    else:
        face = find_face(rgb, mode)
        if face is not None:
            tilt = face.tilt_deg
            box, box_source = face.box, "found"
            how = (f"tilted {face.tilt_deg:+.0f} deg" if face.eyes is not None
                   else "drawn without eyes: the skin-coloured region the hair frames, taken upright")
            log(f"face found at {_box_text(box, 1 / scale)} ({how}); --head-box X0,Y0,X1,Y1 sets it")
        else:
            box, box_source = default_head_box(w, h), "default"
            log(f"warning: no face found (no skin-coloured region with a pair of eyes, or of a face's shape "
                f"under the hair); framing the head by "
                f"default at {_box_text(box, 1 / scale)}; --head-box X0,Y0,X1,Y1 sets it")
    if hair_mask is not None:
        hair = load_mask(hair_mask, full)
        hair = _resized(hair, (h, w)) if scale < 1.0 else hair
        hair_source = f"mask {hair_mask}"
    elif layer_hair is not None:
        hair, hair_source = layer_hair, f"layers {layer_names}"
    else:
        hair, hair_source = segment(rgb, box, mode).hair, "segmentation"
    return Source(rgb, full, box, box_source, tilt, hair, hair_source, boundary_confidence(hair, rgb), lines)


def face_tilt(src: Source, mode: str) -> float:
    """The tilt of the face in ``src``'s box (its eyes', clockwise degrees), 0 where its eyes are
    not found there: a found face's is known already, a given box's is looked for here, only
    when a fit needs it (the cranium)."""
    if src.box_source != "given":
        return src.tilt_deg
    face = find_face(src.rgb, mode)
    return face.tilt_deg if face is not None and box_iou(face.box, src.head_box) >= 0.3 else 0.0


def describe(src: Source) -> str:
    """One line on the hair a fit starts from, and whether to check it."""
    line = (f"hair: {src.hair_source}, {src.hair.mean():.0%} of the drawing; {src.confidence:.0%} of its "
            f"boundary on strong edges")
    if src.confidence < LOW_CONFIDENCE and src.hair_source == "segmentation":
        line += " (low: check the mask, hair_mask.png of a fit, or hand in your own with --hair-mask)"
    return line


def save_mask(path: str | Path, hair: np.ndarray, size: tuple[int, int] | None = None) -> None:
    """The hair mask as an 8-bit grey PNG (white = hair), at ``size`` (w, h) if given."""
    from diffhair.io import save_png

    if size is not None and tuple(size) != (hair.shape[1], hair.shape[0]):
        hair = np.asarray(Image.fromarray(hair.astype(np.uint8) * 255).resize(size, Image.Resampling.NEAREST)) > 127
    save_png(path, hair.astype(np.float64))


def _resized(mask: np.ndarray, size: tuple[int, int], cover: float = 0.5) -> np.ndarray:
    return transform.resize(mask.astype(np.float64), size, order=1, anti_aliasing=True) > cover


def _box_text(box, to_drawing: float) -> str:
    return ",".join(f"{v * to_drawing:.0f}" for v in box)
