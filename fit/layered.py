"""Layered drawings (PSD, OpenRaster): the composite, and the hair and the lines from the layers.

Artists keep the hair on layers of its own, named for it. The hair a fit starts from is then
known, not guessed: the pixels whose topmost visible layer is a hair layer (a layer or group
named for hair, or clipped to one: the shading painted over the hair's base). Line layers are
not in front of anything for that purpose (a line belongs to the region it outlines); their
pixels are the drawing's lines.

PSD is read by psd-tools; OpenRaster (Krita, MyPaint, GIMP) is a zip of PNG layers listed,
topmost first, in ``stack.xml``. Layer names match case-insensitively as whole words
(CamelCase split, plurals allowed: "BackHair", "bangs"), and anywhere in the name in scripts
written without spaces ("後ろ髪"). A name that says "not hair" ("hair clip", "髪飾り") wins over
the group it is in; a name that says nothing takes its group's role, or, clipped, its base's.
"""

from __future__ import annotations

import io
import logging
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
NOT_HAIR_WORDS = ("clip", "pin", "hairpin", "hairclip", "hairband", "hairtie", "band", "ribbon", "tie", "ornament", "accessor", "飾り", "ゴム", "リボン")
LINE_WORDS = ("line", "lineart", "linework", "ink", "outline", "線", "主線", "线稿")


def is_layered(path: str | Path) -> bool:
    return Path(path).suffix.lower() in SUFFIXES


@dataclass
class Layer:
    name: str
    rgba: np.ndarray  # (H, W, 4) float32 in [0, 1], on the canvas, opacity (and clipping) applied
    role: str = "other"  # hair, line or other
    groups: tuple[str, ...] = ()  # the groups it is in, outermost first


@dataclass
class Layered:
    rgb: np.ndarray  # (H, W, 3) the composite over white
    hair: np.ndarray | None  # (H, W) bool, pixels whose topmost visible layer is hair; None without one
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


def _words(name: str) -> str:
    """A layer name as lower-case words: CamelCase and separators split ("BackHair" -> "back hair")."""
    return " ".join(re.sub(r"([a-z])([A-Z])", r"\1 \2", name).replace("_", " ").replace("-", " ").lower().split())


def _has_word(name: str, words) -> bool:
    """Whether one of ``words`` is in ``name``: as a whole word (plural allowed) for Latin
    script, anywhere for scripts written without spaces."""
    text = _words(name)
    return any(re.search(rf"(?<![a-z]){re.escape(w)}(e?s)?(?![a-z])", text) if w.isascii() else w in name
               for w in words)


def _role(name: str, chosen: list[str] | None) -> str | None:
    """hair, line or other (not hair, whatever the group says), or None: nothing said by the
    name (the role of the group or the clipping base applies)."""
    if chosen:
        if name.lower() in chosen:
            return "hair"
        return "line" if _has_word(name, LINE_WORDS) else None
    if _has_word(name, NOT_HAIR_WORDS):
        return "other"
    if _has_word(name, HAIR_WORDS):
        return "hair"
    return "line" if _has_word(name, LINE_WORDS) else None


def read_layered(path: str | Path, hair_layers: list[str] | None = None, max_side: int = 8192,
                 need_hair: bool = True) -> Layered:
    """Composite a PSD or OpenRaster file and find its hair (``hair_layers``: the names of the
    hair layers or groups, instead of matching names). Layers are composited as they are read,
    one at a time, so memory holds the canvas, not the stack. With ``need_hair`` a file with no
    hair layer is refused; without, its ``hair`` is None."""
    path = Path(path)
    if not path.is_file():
        raise DiffhairError(f"{path}: no such file")
    chosen = [n.lower() for n in hair_layers] if hair_layers else None
    walk = (_OraLayers if path.suffix.lower() == ".ora" else _PsdLayers)(path, chosen, max_side)
    canvas = None
    names: list[str] = []
    seen: set[str] = set()
    hair_names, line_names = set(), set()
    for item in walk:
        if isinstance(item, tuple):  # the canvas size comes first
            w, h = item
            canvas = (np.ones((h, w, 3), np.float32), np.zeros((h, w), bool), np.zeros((h, w), bool))
            continue
        rgb, owner, lines = canvas
        lay = item
        names.append(lay.name)
        seen.update(n.lower() for n in (lay.name, *lay.groups))
        a = lay.rgba[..., 3:]
        rgb *= 1.0 - a
        rgb += lay.rgba[..., :3] * a
        if lay.role == "line":
            lines |= a[..., 0] > 0.5
            line_names.add(lay.name)
        else:
            owner[a[..., 0] > 0.5] = lay.role == "hair"
            if lay.role == "hair":
                hair_names.add(lay.name)
    merged = walk.merged
    if chosen:
        missing = [n for n in hair_layers if n.lower() not in seen]
        if missing:
            raise DiffhairError(f"{path}: no visible layer or group named {missing[0]!r} "
                                f"(layers: {', '.join(names) or 'none'})")
    if not hair_names and need_hair:
        raise DiffhairError(f"{path}: no visible layer named for hair (layers: {', '.join(names) or 'none'}); "
                            f"name the hair layers with --hair-layer NAME")
    rgb, owner, lines = canvas
    if merged is not None and merged.shape[:2] == rgb.shape[:2]:
        rgb = merged  # what the painting program drew, blend modes and effects included
    return Layered(rgb.astype(np.float64), owner if hair_names else None, lines if line_names else None,
                   sorted(hair_names), sorted(line_names))


def _checked_size(path: Path, w: int, h: int, max_side: int) -> None:
    if w < 1 or h < 1 or max(w, h) > max_side:
        raise DiffhairError(f"{path}: canvas is {w}x{h} pixels; expected 1 to {max_side} px a side")


def _inherit(own: str | None, inherited: str) -> str:
    """A layer's role: its name's, else its group's (or, clipped, its base layer's)."""
    return own if own is not None else inherited


# ----------------------------------------------------------------------------- PSD


class _PsdLayers:
    """Yields the canvas size, then each visible pixel layer bottom to top; ``merged`` is the
    file's composite once the walk is done."""

    def __init__(self, path: Path, chosen, max_side: int):
        self.path, self.chosen, self.max_side, self.merged = path, chosen, max_side, None

    def __iter__(self):
        try:
            from psd_tools import PSDImage
        except ImportError:  # a dependency, but say what is missing rather than fail with a traceback
            raise DiffhairError(f"{self.path}: reading PSD needs psd-tools (pip install psd-tools)") from None
        logging.getLogger("psd_tools").setLevel(logging.ERROR)  # its warnings are not the user's business
        try:
            psd = PSDImage.open(self.path)
            w, h = psd.width, psd.height
            _checked_size(self.path, w, h, self.max_side)
            yield (w, h)
            yield from self._walk(psd, (w, h), "other", ())
            merged = psd.composite()
        except (DiffhairError, MemoryError):
            raise
        except Exception as e:  # psd-tools raises many kinds on a damaged file
            raise DiffhairError(f"{self.path}: cannot read the PSD file ({type(e).__name__}: {e})") from None
        self.merged = _rgb_over_white(merged) if merged is not None else None

    def _walk(self, group, size, inherited: str, groups: tuple, opacity: float = 1.0):
        base_role, base_alpha = inherited, None
        for layer in group:  # bottom to top
            if not layer.is_visible():
                continue
            clipped = bool(getattr(layer, "clipping", False))
            role = _inherit(_role(layer.name, self.chosen), base_role if clipped else inherited)
            alpha = opacity * layer.opacity / 255.0
            if layer.is_group():
                yield from self._walk(layer, size, role, groups + (layer.name,), alpha)
                if not clipped:
                    base_role, base_alpha = role, None  # a layer clipped to a group takes its role
                continue
            img = layer.topil()
            if img is None:
                continue
            rgba = np.zeros((size[1], size[0], 4), np.float32)
            _paste(rgba, np.asarray(img.convert("RGBA"), np.float32) / 255.0, layer.left, layer.top)
            rgba[..., 3] *= alpha
            if clipped and base_alpha is not None:
                rgba[..., 3] *= base_alpha  # shading painted past its base is not drawn
            else:
                base_role, base_alpha = role, rgba[..., 3].copy()
            yield Layer(layer.name, rgba, role, groups)


def _rgb_over_white(img: Image.Image) -> np.ndarray:
    rgba = np.asarray(img.convert("RGBA"), np.float32) / 255.0
    return rgba[..., :3] * rgba[..., 3:] + (1.0 - rgba[..., 3:])


def _paste(canvas: np.ndarray, tile: np.ndarray, x: int, y: int) -> None:
    h, w = canvas.shape[:2]
    th, tw = tile.shape[:2]
    x0, y0, x1, y1 = max(0, x), max(0, y), min(w, x + tw), min(h, y + th)
    if x1 > x0 and y1 > y0:
        canvas[y0:y1, x0:x1] = tile[y0 - y:y1 - y, x0 - x:x1 - x]


# ----------------------------------------------------------------------------- OpenRaster


class _OraLayers:
    """As _PsdLayers, for OpenRaster: stack.xml lists the topmost first; a stack's x, y offset
    the layers in it."""

    def __init__(self, path: Path, chosen, max_side: int):
        self.path, self.chosen, self.max_side, self.merged = path, chosen, max_side, None

    def __iter__(self):
        try:
            with zipfile.ZipFile(self.path) as z:
                root = ET.fromstring(z.read("stack.xml"))
                w, h = int(root.get("w")), int(root.get("h"))
                _checked_size(self.path, w, h, self.max_side)
                stack = root.find("stack")
                if stack is None:
                    raise ValueError("stack.xml has no stack")
                yield (w, h)
                yield from self._walk(z, stack, (w, h), "other", (), 1.0, 0, 0)
                if "mergedimage.png" in z.namelist():
                    self.merged = _rgb_over_white(self._image(z, "mergedimage.png"))
        except DiffhairError:
            raise
        except (zipfile.BadZipFile, KeyError, ET.ParseError, ValueError, TypeError, OSError,
                Image.DecompressionBombError) as e:
            raise DiffhairError(f"{self.path}: cannot read the OpenRaster file ({type(e).__name__}: {e})") from None

    def _image(self, z: zipfile.ZipFile, src: str) -> Image.Image:
        img = Image.open(io.BytesIO(z.read(src)))
        if max(img.size) > self.max_side:
            raise ValueError(f"{src} is {img.size[0]}x{img.size[1]} pixels")
        return img

    def _walk(self, z, stack, size, inherited: str, groups: tuple, opacity: float, ox: int, oy: int):
        for node in reversed(list(stack)):  # bottom to top
            if node.get("visibility", "visible") == "hidden":
                continue
            name = node.get("name", "")
            role = _inherit(_role(name, self.chosen), inherited)
            alpha = opacity * float(node.get("opacity", 1.0))
            x, y = ox + int(node.get("x", 0)), oy + int(node.get("y", 0))
            if node.tag == "stack":
                yield from self._walk(z, node, size, role, groups + (name,), alpha, x, y)
            elif node.tag == "layer":
                rgba = np.zeros((size[1], size[0], 4), np.float32)
                _paste(rgba, np.asarray(self._image(z, node.get("src")).convert("RGBA"), np.float32) / 255.0, x, y)
                rgba[..., 3] *= alpha
                yield Layer(name, rgba, role, groups)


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
