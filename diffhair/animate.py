"""Animation: the spring-mass hair on a moving head, rendered frame by frame with the GL
renderer and written as GIF or MP4 (``diffhair animate``)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import jax
import numpy as np

from .camera import head_camera
from .errors import DiffhairError
from .io import atomic_path, check_writable_file, to_uint8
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
    sim = HairSimulation(rest, layout.first, layout.size, layout.t, layout.head_center, float(layout.head_radius),
                         body=layout.body)
    dt = 1.0 / fps
    for i in range(-frames * WARMUP_LOOPS if warmup else 0, frames):
        pose, wind = motion(motion_name, (i % frames) / frames, float(layout.head_radius))
        sim.step(dt, pose, wind)
        if i < 0:
            continue
        center = sim.head_center()
        moved = dataclasses.replace(layout, head_center=center)
        yield _frames(moved, sim.positions().astype(np.float32), hair.widths), center, sim


#: GIF frames are kept (one byte a pixel) until the file is written: a loop larger than this is
#: refused with a pointer to MP4, which streams its frames to the encoder.
GIF_MAX_BYTES = 1 << 30


def render_animation(style: Style, out: str | Path, *, frames: int = 48, motion_name: str = "sway",
                     size: tuple[int, int] = (384, 384), fps: int = FPS) -> dict:
    """Render one loop with the GL renderer and write ``out`` (.gif or .mp4, atomically); MP4
    frames go to the encoder as they are rendered, so memory does not grow with the loop."""
    from .gl import GLRenderer

    out = Path(out)
    kind = out.suffix.lower()
    if kind not in (".gif", ".mp4"):
        raise DiffhairError(f"--out {out}: expected a .gif or .mp4 file name")
    check_writable_file(out)
    if not 1 <= frames <= 2000:
        raise DiffhairError(f"--frames: expected 1 to 2000, got {frames}")
    w, h = size
    if kind == ".gif" and frames * w * h > GIF_MAX_BYTES:
        raise DiffhairError(f"--out {out}: a GIF of {frames} frames at {w}x{h} needs "
                            f"{frames * w * h / 2**30:.1f} GiB of frames in memory (at most "
                            f"{GIF_MAX_BYTES / 2**30:.0f}); write an .mp4, or fewer or smaller frames")
    layout, _, shading = build(style)
    camera = head_camera(w, h, head_center=style.head_center, head_radius=style.head_radius)
    worst = {"max_stretch": 0.0, "min_clearance": np.inf}
    n = 0
    with atomic_path(out) as tmp, (_Gif(tmp, fps) if kind == ".gif" else _Mp4(tmp, fps, w, h, out)) as sink:
        renderer = GLRenderer(layout, w, h)
        try:
            for parts, center, sim in simulate(style, motion_name, frames, fps=fps):
                layers = renderer.render(parts, shading, camera, head_center=center)
                a = layers.composite[..., 3:]
                sink.add(to_uint8(layers.composite[..., :3] * a + (1.0 - a)))
                n += 1
                now, rest = sim.segment_lengths()
                real = rest > 1e-9
                worst["max_stretch"] = max(worst["max_stretch"], float(np.abs(now[real] / rest[real] - 1).max()))
                clear = np.linalg.norm(sim.positions() - center, axis=1).min() / float(layout.head_radius) - 1.0
                worst["min_clearance"] = min(worst["min_clearance"], float(clear))
        finally:
            renderer.release()
    return {"frames": n, "motion": motion_name, "size": [w, h], **worst}


class _Gif:
    """Frames quantized to the first frame's palette as they come (cel shading has few colours;
    no dithering), written as one looping GIF on a clean exit."""

    def __init__(self, path: Path, fps: int):
        self.path, self.fps, self.frames, self.palette = path, fps, [], None

    def __enter__(self):
        return self

    def add(self, rgb: np.ndarray) -> None:
        from PIL import Image

        im = Image.fromarray(rgb)
        if self.palette is None:
            self.palette = im.quantize(colors=255, method=Image.Quantize.MEDIANCUT)
        self.frames.append(im.quantize(palette=self.palette, dither=Image.Dither.NONE))

    def __exit__(self, kind, *_):
        if kind is None:
            self.frames[0].save(self.path, format="GIF", save_all=True, append_images=self.frames[1:],
                                duration=round(1000 / self.fps), loop=0, disposal=1)
        self.frames = []


class _Mp4:
    """An ffmpeg process (imageio-ffmpeg's) reading raw frames on its stdin, H.264 out."""

    def __init__(self, path: Path, fps: int, w: int, h: int, out: Path):
        try:
            import imageio_ffmpeg
        except ImportError:
            raise DiffhairError(f"--out {out}: MP4 needs imageio-ffmpeg (pip install 'diffhair[video]'); "
                                "or write a .gif") from None
        import subprocess

        self.out = out
        self.h, self.w = h - h % 2, w - w % 2  # H.264 in yuv420p wants even sizes
        cmd = [imageio_ffmpeg.get_ffmpeg_exe(), "-loglevel", "error", "-y", "-f", "rawvideo", "-pix_fmt", "rgb24",
               "-s", f"{self.w}x{self.h}", "-r", str(fps), "-i", "-", "-c:v", "libx264", "-pix_fmt", "yuv420p",
               "-crf", "18", "-f", "mp4", str(path)]
        self.proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)

    def __enter__(self):
        return self

    def add(self, rgb: np.ndarray) -> None:
        try:
            self.proc.stdin.write(np.ascontiguousarray(rgb[:self.h, :self.w]).tobytes())
        except BrokenPipeError:  # ffmpeg stopped: its message is read on exit
            pass

    def __exit__(self, kind, *_):
        if kind is not None:
            self.proc.kill()
            self.proc.wait()
            for pipe in (self.proc.stdin, self.proc.stderr):
                try:
                    pipe.close()
                except BrokenPipeError:
                    pass
            return
        try:
            self.proc.stdin.close()
        except BrokenPipeError:
            pass
        err = self.proc.stderr.read()
        self.proc.stderr.close()
        if self.proc.wait() != 0:
            raise DiffhairError(f"--out {self.out}: ffmpeg failed ({err.decode(errors='replace').strip()[:200]})")
