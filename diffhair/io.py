"""Writing results: atomic files and 8-bit PNGs."""

from __future__ import annotations

import contextlib
import io
import os
import tempfile
from pathlib import Path

import numpy as np

from .errors import DiffhairError


@contextlib.contextmanager
def atomic_path(path: Path):
    """A temporary file beside ``path`` for the caller (or a program it starts) to write; on a
    clean exit it is synced and renamed over ``path`` and the folder synced, so a crash never
    leaves a truncated file behind (and the rename survives a power cut); on an error it is
    removed."""
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=folder)
        os.close(fd)
    except OSError as e:
        raise DiffhairError(f"{path}: cannot write here ({e.strerror or e})") from None
    try:
        yield Path(tmp)
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes 0600; outputs get the usual mode
        os.replace(tmp, path)
        _sync_folder(folder)
    except OSError as e:
        _remove_quietly(tmp)
        raise DiffhairError(f"{path}: cannot write ({e.strerror or e})") from None
    except BaseException:
        _remove_quietly(tmp)
        raise


def check_writable_file(path: str | os.PathLike, flag: str = "--out") -> None:
    """Refuse, before any work is done, an output file that could not be written: its folder
    missing, not a folder, or one this process may not write in. Leaves nothing behind."""
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.exists():
        raise DiffhairError(f"{flag} {path}: folder {folder} does not exist")
    _probe(folder, f"{flag} {path}")


def check_writable_folder(folder: str | os.PathLike, flag: str = "--out") -> None:
    """Refuse, before any work is done and without creating it, an output folder that could not
    be made or written: it, or the nearest of its parents that exists, must be a folder this
    process may write in."""
    folder = Path(folder)
    existing = folder
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    _probe(existing, f"{flag} {folder}")


def _probe(folder: Path, said: str) -> None:
    """A temporary file made and removed in ``folder``: the write a result will need (a test of
    permissions alone is wrong for root, read-only mounts and ACLs)."""
    if not folder.is_dir():
        raise DiffhairError(f"{said}: {folder} is not a folder")
    try:
        fd, tmp = tempfile.mkstemp(prefix=".diffhair-write-test.", dir=folder)
    except OSError as e:
        raise DiffhairError(f"{said}: cannot write in {folder} ({e.strerror or e})") from None
    os.close(fd)
    _remove_quietly(tmp)


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (:func:`atomic_path`)."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            f.write(data)


def _process_umask() -> int:
    """The umask, read without changing it where Linux says it (another thread could create a
    file in the moment a set-and-restore leaves it at 0); at import otherwise."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


_UMASK = _process_umask()


def _sync_folder(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:  # some file systems cannot sync a folder: the rename is still atomic
        pass
    finally:
        os.close(fd)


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
