"""Layered drawings (PSD, OpenRaster): the composite, and the hair and the lines from the layers.

Artists keep the hair on layers of its own, named for it. The hair a fit starts from is then
known, not guessed: the pixels whose topmost visible layer is a hair layer (a layer or group
named for hair, or clipped to one: the shading painted over the hair's base). Line layers are
not in front of anything for that purpose (a line belongs to the region it outlines); their
pixels are the drawing's lines.

PSD is read by psd-tools; OpenRaster (Krita, MyPaint, GIMP) is a zip of PNG layers listed,
topmost first, in ``stack.xml``. Layer names match case-insensitively, anywhere in the name.
"""

from __future__ import annotations

import io
import re
import xml.etree.ElementTree as ET
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from PIL import Image

from diffhair.errors import DiffhairError

SUFFIXES = (".psd", ".psb", ".ora")
#: Words that name a hair layer, and words that name a thing worn on the hair instead
#: ("hair clip", "髪飾り": hair ornament).
HAIR_WORDS = ("hair", "bang", "fringe", "ahoge", "ponytail", "twintail", "braid", "lock",
              "髪", "前髪", "後ろ髪", "後髪", "横髪", "もみあげ", "アホ毛", "头发", "刘海", "머리")
NOT_HAIR_WORDS = ("clip", "pin", "band", "ribbon", "tie", "ornament", "accessor", "飾り", "ゴム", "リボン")
LINE_WORDS = ("line", "ink", "outline", "線", "主線", "线稿")


def is_layered(path: str | Path) -> bool:
    return Path(path).suffix.lower() in SUFFIXES


@dataclass
class Layer:
    name: str
    rgba: np.ndarray  # (H, W, 4) float in [0, 1], on the canvas, opacity applied
    role: str = "other"  # hair, line or other
    groups: tuple[str, ...] = ()  # the groups it is in, outermost first


@dataclass
class Layered:
    rgb: np.ndarray  # (H, W, 3) the composite over white
    hair: np.ndarray  # (H, W) bool, pixels whose topmost visible layer is hair
    lines: np.ndarray | None  # (H, W) bool, where a line layer has ink; None without one
    hair_layers: list[str] = field(default_factory=list)
    line_layers: list[str] = field(default_factory=list)


def canvas_size(path: str | Path) -> tuple[int, int]:
    """The (width, height) of a layered file, with the same one-line errors as reading it."""
    path = Path(path)
    if not path.is_file():
        raise DiffhairError(f"{path}: no such file")
    if path.suffix.lower() == ".ora":
        try:
            with zipfile.ZipFile(path) as z:
                root = ET.fromstring(z.read("stack.xml"))
                return int(root.get("w")), int(root.get("h"))
        except (zipfile.BadZipFile, KeyError, ET.ParseError, ValueError, TypeError, OSError) as e:
            raise DiffhairError(f"{path}: cannot read the OpenRaster file ({type(e).__name__}: {e})") from None
    try:
        from psd_tools import PSDImage

        psd = PSDImage.open(path)
        return psd.width, psd.height
    except Exception as e:  # psd-tools raises many kinds on a damaged file
        raise DiffhairError(f"{path}: cannot read the PSD file ({type(e).__name__}: {e})") from None


def _has_word(name: str, words) -> bool:
    low = name.lower()
    return any(re.search(r"(?<![a-z])" + re.escape(w) if w.isascii() else re.escape(w), low) for w in words)


def _role(name: str, chosen: list[str] | None) -> str:
    if chosen:
        return "hair" if name.lower() in chosen else ("line" if _has_word(name, LINE_WORDS) else "other")
    if _has_word(name, NOT_HAIR_WORDS):
        return "other"
    if _has_word(name, HAIR_WORDS):
        return "hair"
    return "line" if _has_word(name, LINE_WORDS) else "other"


def read_layered(path: str | Path, hair_layers: list[str] | None = None, max_side: int = 8192) -> Layered:
    """Composite a PSD or OpenRaster file and find its hair (``hair_layers``: the names of the
    hair layers or groups, instead of matching names)."""
    path = Path(path)
    if not path.is_file():
        raise DiffhairError(f"{path}: no such file")
    chosen = [n.lower() for n in hair_layers] if hair_layers else None
    reader = _read_ora if path.suffix.lower() == ".ora" else _read_psd
    size, layers, merged = reader(path, chosen, max_side)
    names = [lay.name for lay in layers]
    if chosen:
        missing = [n for n in hair_layers if n.lower() not in {m.lower() for m in _all_names(layers)}]
        if missing:
            raise DiffhairError(f"{path}: no visible layer or group named {missing[0]!r} (layers: {', '.join(names) or 'none'})")
    hair_names = sorted({lay.name for lay in layers if lay.role == "hair"})
    if not hair_names:
        raise DiffhairError(f"{path}: no visible layer named for hair (layers: {', '.join(names) or 'none'}); "
                            f"name the hair layers with --hair-layer NAME")
    w, h = size
    owner = np.zeros((h, w), bool)
    lines = np.zeros((h, w), bool)
    rgb = np.ones((h, w, 3))
    for lay in layers:  # bottom to top
        a = lay.rgba[..., 3]
        rgb = lay.rgba[..., :3] * a[..., None] + rgb * (1.0 - a[..., None])
        if lay.role == "line":
            lines |= a > 0.5
        else:
            solid = a > 0.5
            owner[solid] = lay.role == "hair"
    if merged is not None and merged.shape[:2] == (h, w):
        rgb = merged  # what the painting program drew, blend modes and effects included
    line_names = sorted({lay.name for lay in layers if lay.role == "line"})
    return Layered(rgb, owner, lines if line_names else None, hair_names, line_names)


def _all_names(layers: list[Layer]) -> set[str]:
    names = set()
    for lay in layers:
        names.add(lay.name)
        names.update(lay.groups)
    return names


def _checked_size(path: Path, w: int, h: int, max_side: int) -> None:
    if w < 1 or h < 1 or max(w, h) > max_side:
        raise DiffhairError(f"{path}: canvas is {w}x{h} pixels; expected 1 to {max_side} px a side")


# ----------------------------------------------------------------------------- PSD


def _read_psd(path: Path, chosen, max_side):
    try:
        from psd_tools import PSDImage
    except ImportError:  # a dependency, but say what is missing rather than fail with a traceback
        raise DiffhairError(f"{path}: reading PSD needs psd-tools (pip install psd-tools)") from None
    try:
        psd = PSDImage.open(path)
        w, h = psd.width, psd.height
        _checked_size(path, w, h, max_side)
        layers: list[Layer] = []
        _walk_psd(psd, (w, h), layers, chosen, "other", ())
        merged = psd.composite()
    except DiffhairError:
        raise
    except Exception as e:  # psd-tools raises many kinds on a damaged file
        raise DiffhairError(f"{path}: cannot read the PSD file ({type(e).__name__}: {e})") from None
    return (w, h), layers, _rgb_over_white(merged) if merged is not None else None


def _walk_psd(group, size, out: list, chosen, inherited: str, groups: tuple) -> None:
    base_role = inherited
    for layer in group:  # bottom to top
        if not layer.is_visible():
            continue
        own = _role(layer.name, chosen)
        role = own if own != "other" else inherited
        if layer.is_group():
            _walk_psd(layer, size, out, chosen, role, groups + (layer.name,))
            continue
        if getattr(layer, "clipping", False) or getattr(layer, "clipping_layer", False):
            role = base_role  # shading clipped to the layer below is part of it
        else:
            base_role = role
        img = layer.topil()
        if img is None:
            continue
        rgba = np.zeros((size[1], size[0], 4))
        _paste(rgba, np.asarray(img.convert("RGBA"), np.float64) / 255.0, layer.left, layer.top)
        rgba[..., 3] *= layer.opacity / 255.0
        out.append(Layer(layer.name, rgba, role, groups))


def _rgb_over_white(img: Image.Image) -> np.ndarray:
    rgba = np.asarray(img.convert("RGBA"), np.float64) / 255.0
    return rgba[..., :3] * rgba[..., 3:] + (1.0 - rgba[..., 3:])


def _paste(canvas: np.ndarray, tile: np.ndarray, x: int, y: int) -> None:
    h, w = canvas.shape[:2]
    th, tw = tile.shape[:2]
    x0, y0, x1, y1 = max(0, x), max(0, y), min(w, x + tw), min(h, y + th)
    if x1 > x0 and y1 > y0:
        canvas[y0:y1, x0:x1] = tile[y0 - y:y1 - y, x0 - x:x1 - x]


# ----------------------------------------------------------------------------- OpenRaster


def _read_ora(path: Path, chosen, max_side):
    try:
        with zipfile.ZipFile(path) as z:
            root = ET.fromstring(z.read("stack.xml"))
            w, h = int(root.get("w")), int(root.get("h"))
            _checked_size(path, w, h, max_side)
            stack = root.find("stack")
            if stack is None:
                raise ValueError("stack.xml has no stack")
            layers: list[Layer] = []
            _walk_ora(z, stack, (w, h), layers, chosen, "other", (), max_side)
            merged = None
            if "mergedimage.png" in z.namelist():
                merged = _rgb_over_white(Image.open(io.BytesIO(z.read("mergedimage.png"))))
    except DiffhairError:
        raise
    except (zipfile.BadZipFile, KeyError, ET.ParseError, ValueError, TypeError, OSError) as e:
        raise DiffhairError(f"{path}: cannot read the OpenRaster file ({type(e).__name__}: {e})") from None
    return (w, h), layers, merged


def _walk_ora(z: zipfile.ZipFile, stack, size, out: list, chosen, inherited: str, groups: tuple,
              max_side: int, opacity: float = 1.0) -> None:
    for node in reversed(list(stack)):  # stack.xml lists the topmost first
        if node.get("visibility", "visible") == "hidden":
            continue
        name = node.get("name", "")
        own = _role(name, chosen)
        role = own if own != "other" else inherited
        alpha = opacity * float(node.get("opacity", 1.0))
        if node.tag == "stack":
            _walk_ora(z, node, size, out, chosen, role, groups + (name,), max_side, alpha)
        elif node.tag == "layer":
            img = Image.open(io.BytesIO(z.read(node.get("src"))))
            if max(img.size) > max_side:
                raise ValueError(f"layer {name!r} is {img.size[0]}x{img.size[1]} pixels")
            rgba = np.zeros((size[1], size[0], 4))
            _paste(rgba, np.asarray(img.convert("RGBA"), np.float64) / 255.0,
                   int(node.get("x", 0)), int(node.get("y", 0)))
            rgba[..., 3] *= alpha
            out.append(Layer(name, rgba, role, groups))


def write_ora(path: str | Path, layers: list[tuple[str, np.ndarray]], hidden: tuple[str, ...] = ()) -> None:
    """An OpenRaster file of float RGBA layers (bottom to top), with its merged image."""
    h, w = layers[0][1].shape[:2]
    rgb = np.ones((h, w, 3))
    buf = io.BytesIO()
    entries = []
    with zipfile.ZipFile(buf, "w") as z:
        z.writestr(zipfile.ZipInfo("mimetype"), "image/openraster")  # first and stored, as the spec asks
        for k, (name, rgba) in enumerate(layers):
            src = f"data/layer{k}.png"
            z.writestr(src, _png(rgba))
            vis = "hidden" if name in hidden else "visible"
            entries.append(f'    <layer name="{_xml(name)}" src="{src}" x="0" y="0" opacity="1.0" visibility="{vis}"/>')
            if vis == "visible":
                rgb = rgba[..., :3] * rgba[..., 3:] + rgb * (1.0 - rgba[..., 3:])
        z.writestr("stack.xml", f'<?xml version="1.0" encoding="UTF-8"?>\n<image version="0.0.5" w="{w}" h="{h}">\n'
                   f"  <stack>\n" + "\n".join(reversed(entries)) + "\n  </stack>\n</image>\n")
        z.writestr("mergedimage.png", _png(rgb))
    Path(path).write_bytes(buf.getvalue())


def _png(image: np.ndarray) -> bytes:
    from diffhair.io import to_uint8

    arr = to_uint8(image)
    out = io.BytesIO()
    Image.fromarray(arr, "RGBA" if arr.shape[2] == 4 else "RGB").save(out, format="PNG")
    return out.getvalue()


def _xml(s: str) -> str:
    return s.replace("&", "&amp;").replace('"', "&quot;").replace("<", "&lt;").replace(">", "&gt;")
