"""Animation: the spring-mass hair on a moving head, rendered frame by frame with the GL
renderer and written as GIF or MP4 (``diffhair animate``)."""

from __future__ import annotations

import dataclasses
import io
from pathlib import Path

import jax
import numpy as np

from .camera import head_camera
from .errors import DiffhairError
from .io import atomic_write_bytes, to_uint8
from .model import build, particle_frames, particles
from .physics import MOTIONS, HairSimulation, motion
from .style import Style

FPS = 24
#: Loops run once before recording, so the first frame is already in motion, not at rest.
WARMUP_LOOPS = 1

_frames = jax.jit(particle_frames)


def simulate(style: Style, motion_name: str, frames: int, *, fps: int = FPS, warmup: bool = True):
    """Yield (particles, head centre) for each frame of one loop of ``motion_name``."""
    if motion_name not in MOTIONS:
        raise DiffhairError(f"--motion: unknown motion {motion_name!r} (choose from {', '.join(MOTIONS)})")
    layout, hair, _ = build(style)
    rest = np.asarray(particles(layout, hair).position)
    sim = HairSimulation(rest, layout.first, layout.size, layout.t, layout.head_center, float(layout.head_radius))
    dt = 1.0 / fps
    for i in range(-frames * WARMUP_LOOPS if warmup else 0, frames):
        pose, wind = motion(motion_name, (i % frames) / frames, float(layout.head_radius))
        sim.step(dt, pose, wind)
        if i < 0:
            continue
        center = sim.head_center()
        moved = dataclasses.replace(layout, head_center=center)
        yield _frames(moved, sim.positions().astype(np.float32), hair.widths), center, sim


def render_animation(style: Style, out: str | Path, *, frames: int = 48, motion_name: str = "sway",
                     size: tuple[int, int] = (384, 384), fps: int = FPS) -> dict:
    """Render one loop with the GL renderer and write ``out`` (.gif or .mp4, atomically)."""
    from .gl import GLRenderer

    out = Path(out)
    kind = out.suffix.lower()
    if kind not in (".gif", ".mp4"):
        raise DiffhairError(f"--out {out}: expected a .gif or .mp4 file name")
    if not (out.parent if str(out.parent) else Path(".")).is_dir():
        raise DiffhairError(f"--out {out}: folder {out.parent} does not exist")
    if not 1 <= frames <= 2000:
        raise DiffhairError(f"--frames: expected 1 to 2000, got {frames}")
    w, h = size
    layout, _, shading = build(style)
    camera = head_camera(w, h, head_center=style.head_center, head_radius=style.head_radius)
    renderer = GLRenderer(layout, w, h)
    images, worst = [], {"max_stretch": 0.0, "min_clearance": np.inf}
    try:
        for parts, center, sim in simulate(style, motion_name, frames, fps=fps):
            layers = renderer.render(parts, shading, camera, head_center=center)
            a = layers.composite[..., 3:]
            images.append(to_uint8(layers.composite[..., :3] * a + (1.0 - a)))
            now, rest = sim.segment_lengths()
            real = rest > 1e-9
            worst["max_stretch"] = max(worst["max_stretch"], float(np.abs(now[real] / rest[real] - 1).max()))
            clear = np.linalg.norm(sim.positions() - center, axis=1).min() / float(layout.head_radius) - 1.0
            worst["min_clearance"] = min(worst["min_clearance"], float(clear))
    finally:
        renderer.release()
    atomic_write_bytes(out, _encode(images, kind, fps, out))
    return {"frames": len(images), "motion": motion_name, "size": [w, h], **worst}


def _encode(images: list[np.ndarray], kind: str, fps: int, out: Path) -> bytes:
    if kind == ".gif":
        from PIL import Image

        pil = [Image.fromarray(im) for im in images]
        # One adaptive palette for the loop (cel shading has few colours), no dithering.
        palette = pil[0].quantize(colors=255, method=Image.Quantize.MEDIANCUT)
        frames = [im.quantize(palette=palette, dither=Image.Dither.NONE) for im in pil]
        buf = io.BytesIO()
        frames[0].save(buf, format="GIF", save_all=True, append_images=frames[1:], duration=round(1000 / fps),
                       loop=0, disposal=1)
        return buf.getvalue()
    try:
        import imageio_ffmpeg
    except ImportError:
        raise DiffhairError(f"--out {out}: MP4 needs imageio-ffmpeg (pip install 'diffhair[video]'); "
                            "or write a .gif") from None
    import subprocess
    import tempfile

    h, w = images[0].shape[:2]
    h, w = h - h % 2, w - w % 2  # H.264 in yuv420p wants even sizes
    raw = b"".join(np.ascontiguousarray(im[:h, :w]).tobytes() for im in images)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "out.mp4"
        cmd = [imageio_ffmpeg.get_ffmpeg_exe(), "-loglevel", "error", "-y", "-f", "rawvideo", "-pix_fmt", "rgb24",
               "-s", f"{w}x{h}", "-r", str(fps), "-i", "-", "-c:v", "libx264", "-pix_fmt", "yuv420p", "-crf", "18",
               str(path)]
        done = subprocess.run(cmd, input=raw, capture_output=True)
        if done.returncode != 0:
            raise DiffhairError(f"--out {out}: ffmpeg failed ({done.stderr.decode(errors='replace').strip()[:200]})")
        return path.read_bytes()
