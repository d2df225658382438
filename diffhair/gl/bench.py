"""``diffhair bench``'s OpenGL figures (SPEC 7): the full pipeline at 512 x 512 with the paper's
model size (1,871 particles, 737 specular points), under a moving camera and light, so every
frame re-sorts the strands, re-runs the relative order and rebuilds the highlight strips; each
frame ends in glFinish. Also a scale curve over the particle count."""

from __future__ import annotations

import time

import equinox as eqx
import jax.numpy as jnp
import numpy as np

PAPER_PARTICLES, PAPER_SPECULAR = 1871, 737
GL_SIZE = 512
GL_TEMPLATE = "long"
SCALE = (2_000, 20_000, 200_000)


def paper_sized(style, particles: int = PAPER_PARTICLES, specular: int = PAPER_SPECULAR):
    """``style`` with ``particles`` billboards and the specular ratio that gives ``specular``
    sample points (bisection on the host; the count is monotone in the ratio)."""
    from ..model import model_sizes

    style = style.replace(particles=particles)
    lo, hi = 0.05, 1.0
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if model_sizes(style.replace(specular_ratio=mid))[2] < specular:
            lo = mid
        else:
            hi = mid
    return style.replace(specular_ratio=hi)


def _views(style, shading, frames: int):
    """A camera orbiting and a light turning, one per frame (made before timing)."""
    from ..camera import head_camera

    out = []
    for i in range(frames):
        a = 2.0 * np.pi * i / frames
        camera = head_camera(GL_SIZE, GL_SIZE, head_center=style.head_center, head_radius=style.head_radius,
                             yaw_deg=30.0 * np.sin(a), pitch_deg=8.0 * np.sin(2.0 * a))
        light = np.array([0.6 * np.sin(a), 0.6, 0.6 + 0.3 * np.cos(a)])
        lit = eqx.tree_at(lambda s: s.light_direction, shading, jnp.asarray(light / np.linalg.norm(light), jnp.float32))
        out.append((camera, lit))
    return out


def _fps(style, frames: int, ctx) -> dict:
    from ..model import build
    from .renderer import GLRenderer

    layout, hair, shading = build(style)
    renderer = GLRenderer(layout, GL_SIZE, GL_SIZE, ctx=ctx)
    views = _views(style, shading, frames)
    for camera, lit in views[:3]:  # warm-up: shader variants, the strip program's compile
        renderer.render(hair, lit, camera, read=False)
    ctx.finish()
    times, host, segments = [], [], []
    for camera, lit in views:
        t = time.perf_counter()
        renderer.render(hair, lit, camera, read=False)
        ctx.finish()
        times.append(time.perf_counter() - t)
        host.append(renderer.last_stats["host_s"])
        segments.append(renderer.last_stats["strip_segments"])
    renderer.release()
    return {"fps": frames / sum(times), "frame_ms": 1e3 * float(np.median(times)),
            "host_ms": 1e3 * float(np.median(host)), "particles": layout.n_particles,
            "specular": layout.n_specular, "segments": float(np.mean(segments))}


def run_gl_bench(frames: int = 240, scale: tuple[int, ...] = SCALE) -> dict:
    from ..templates import template
    from .context import headless_context

    ctx = headless_context()
    style = paper_sized(template(GL_TEMPLATE))
    main = _fps(style, frames, ctx)
    result = {
        "gl_renderer": ctx.info["GL_RENDERER"], "gl_size": GL_SIZE, "gl_template": GL_TEMPLATE,
        "gl_particles": main["particles"], "gl_specular_points": main["specular"],
        "gl_fps": round(main["fps"], 1), "gl_frame_ms": round(main["frame_ms"], 2),
        "gl_host_ms": round(main["host_ms"], 2), "gl_strip_segments": round(main["segments"], 1),
    }
    curve = {}
    for n in scale:
        big = paper_sized(template(GL_TEMPLATE), particles=n, specular=int(round(n * PAPER_SPECULAR / PAPER_PARTICLES)))
        curve[str(n)] = round(_fps(big, max(6, min(60, 120_000 // n)), ctx)["fps"], 1)
    result["gl_fps_scale"] = curve
    ctx.release()
    return result
