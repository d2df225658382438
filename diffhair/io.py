"""Writing results: atomic files and 8-bit PNGs."""

from __future__ import annotations

import io
import os
import tempfile
from pathlib import Path

import numpy as np

from .errors import DiffhairError


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder and a rename, so a
    crash never leaves a truncated file behind."""
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=folder)
    except OSError as e:
        raise DiffhairError(f"{path}: cannot write here ({e.strerror or e})") from None
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; outputs get the usual mode
        os.replace(tmp, path)
    except OSError as e:
        _remove_quietly(tmp)
        raise DiffhairError(f"{path}: cannot write ({e.strerror or e})") from None
    except BaseException:
        _remove_quietly(tmp)
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _remove_quietly(p: str) -> None:
    try:
        os.unlink(p)
    except OSError:
        pass


def to_uint8(image: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(np.asarray(image, dtype=np.float64) * 255.0), 0, 255).astype(np.uint8)


def save_png(path: str | os.PathLike, image: np.ndarray) -> None:
    """Save a float image in [0, 1]: (h, w) grayscale, (h, w, 3) RGB or (h, w, 4) RGBA."""
    from PIL import Image

    arr = to_uint8(image)
    mode = {2: "L", 3: {3: "RGB", 4: "RGBA"}}
    m = mode[2] if arr.ndim == 2 else mode[3][arr.shape[2]]
    buf = io.BytesIO()
    Image.fromarray(arr, m).save(buf, format="PNG")
    atomic_write_bytes(Path(path), buf.getvalue())
