"""``diffhair bench``: the figures of SPEC section 7, measured on this machine.

JAX workload (SPEC 7): the ``long`` template (2,000 particles) at the default framing, 256 x 256,
soft sharpness as fitting uses it, every pass rendered; the loss is the mean squared difference of
the composite and the highlight layer from a target rendered with other shading. ``jax_fwd_ms``
times render + loss, ``jax_fwd_bwd_ms`` its value and gradient with respect to every hair and
shading parameter; both include the host-side draw order, median of ``repeats`` runs after
warm-up. ``jax_compile_s`` is the first call of the gradient, capacity planning included.

Demo (SPEC 7): ``diffhair demo`` with default settings in the same process, with no compile
cache on disk: ``demo_s`` its wall time, ``demo_compile_s`` the part spent tracing, lowering and
compiling (``diffhair.fit.bench``; the CLI adds them, the core never imports the fit).
"""

from __future__ import annotations

import platform
import time

import numpy as np

from .runtime import peak_memory_mb

BENCH_TEMPLATE = "long"
BENCH_SIZE = 256


def _median_ms(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return 1e3 * float(np.median(times))


def splats_per_pixel(items: dict, aa_px: float, coverage: np.ndarray) -> float:
    """Mean number of segment splats whose footprint reaches a covered pixel (coverage > 0.5)."""
    h, w = coverage.shape
    count = np.zeros((h, w), np.int32)
    x, y, dx, dy, r, dr = (np.asarray(items[k], dtype=np.float64) for k in ("x", "y", "dx", "dy", "r", "dr"))
    for cx, cy, ex, ey, ra, rd in zip(x, y, dx, dy, r, dr):
        big = max(ra, ra + rd)
        reach = np.sqrt(big * big + big * aa_px)
        x0, x1 = max(int(min(cx, cx + ex) - reach), 0), min(int(max(cx, cx + ex) + reach) + 1, w)
        y0, y1 = max(int(min(cy, cy + ey) - reach), 0), min(int(max(cy, cy + ey) + reach) + 1, h)
        if x0 >= x1 or y0 >= y1:
            continue
        px = (np.arange(x0, x1) + 0.5 - cx)[None, :]
        py = (np.arange(y0, y1) + 0.5 - cy)[:, None]
        len2 = ex * ex + ey * ey
        u = np.clip((px * ex + py * ey) / len2, 0.0, 1.0) if len2 > 1e-4 else np.zeros_like(px * py)
        rr = ra + u * rd
        d2 = (px - u * ex) ** 2 + (py - u * ey) ** 2
        count[y0:y1, x0:x1] += (d2 < rr * rr + rr * aa_px).astype(np.int32)
    covered = coverage > 0.5
    return float(count[covered].mean()) if covered.any() else 0.0


def run_bench(only: str | None = None, repeats: int = 7) -> dict:
    import jax

    result: dict = {"machine": f"{platform.machine()} {platform.processor() or ''}".strip(),
                    "jax_backend": jax.default_backend(), "jax_version": jax.__version__}
    if only in (None, "jax"):
        result.update(_jax_bench(repeats))
    result["peak_rss_mb"] = peak_rss_mb()
    return result


def peak_rss_mb() -> float:
    return peak_memory_mb()


def _jax_bench(repeats: int) -> dict:
    import equinox as eqx
    import jax
    import jax.numpy as jnp

    from .camera import head_camera
    from .model import build, particles, segment_ends
    from .render import Renderer, Sharpness, overflow, render_layers
    from .render.splat import project_segments
    from .templates import template

    result: dict = {}
    style = template(BENCH_TEMPLATE)
    layout, hair, shading = build(style)
    size = BENCH_SIZE
    camera = head_camera(size, size)
    sharp = Sharpness.soft()
    renderer = Renderer(layout, size, size)
    other_light = jnp.asarray([-0.3, 0.7, 0.65])
    target_shading = eqx.tree_at(lambda s: s.light_direction, shading, other_light / jnp.linalg.norm(other_light))

    t0 = time.perf_counter()
    config = renderer.plan_views([(hair, target_shading, camera), (hair, shading, camera)], sharp)
    target = renderer(hair, target_shading, camera, sharp)

    def loss(hair, shading, order):
        layers = render_layers(layout, config, hair, shading, camera, sharp, order)
        return (jnp.mean((layers.composite - target.composite) ** 2)
                + jnp.mean((layers.highlight - target.highlight) ** 2)), layers.stats

    value = jax.jit(loss)
    value_and_grad = jax.jit(jax.value_and_grad(loss, argnums=(0, 1), has_aux=True))
    order = renderer.order(hair, camera)
    jax.block_until_ready(value_and_grad(hair, shading, order))
    result["jax_compile_s"] = round(time.perf_counter() - t0, 2)
    jax.block_until_ready(value(hair, shading, order))

    def fwd():
        jax.block_until_ready(value(hair, shading, renderer.order(hair, camera)))

    def fwd_bwd():
        jax.block_until_ready(value_and_grad(hair, shading, renderer.order(hair, camera)))

    fwd(), fwd_bwd()
    result["jax_fwd_ms"] = round(_median_ms(fwd, repeats), 1)
    result["jax_fwd_bwd_ms"] = round(_median_ms(fwd_bwd, repeats), 1)
    (_, stats), _ = value_and_grad(hair, shading, order)
    layers = renderer(hair, shading, camera, sharp)
    items, _, _ = project_segments(particles(layout, hair), segment_ends(layout), camera, sharp.aa_px)
    coverage = np.asarray(layers.coverage)
    result.update({
        "template": BENCH_TEMPLATE, "size": size, "particles": layout.n_particles, "strands": layout.n_strands,
        "specular_points": layout.n_specular,
        "hair_coverage": round(float((coverage > 0.5).mean()), 3),
        "splats_per_pixel": round(splats_per_pixel(items, float(sharp.aa_px), coverage), 1),
        "tile_pairs": int(stats["tile_pairs"]), "rows": config.max_rows, "chunk": config.chunk,
        "overflow": overflow(stats),
    })
    return result


def format_table(result: dict) -> str:
    labels = {
        "jax_compile_s": "JAX first call (compile + planning), s",
        "jax_fwd_ms": "JAX render + loss, ms",
        "jax_fwd_bwd_ms": "JAX render + loss + gradient, ms",
        "hair_coverage": "hair coverage (fraction of pixels)",
        "splats_per_pixel": "splats per covered pixel (mean)",
        "overflow": "capacity overflow (must be 0)",
        "gl_fps": "OpenGL full pipeline, 512x512, frames/s",
        "gl_frame_ms": "  per frame (median), ms",
        "gl_host_ms": "  of which host: order, strips, upload, ms",
        "gl_strip_segments": "  highlight strip segments per frame",
        "gl_fps_scale": "  frames/s by particle count",
        "demo_s": "diffhair demo (fit, 512x512, cold), s",
        "demo_compile_s": "  of which tracing + compiling, s",
        "demo_hair_iou": "  its hair IoU",
        "peak_rss_mb": "peak memory, MB",
    }
    lines = [f"diffhair bench on {result.get('machine')} (JAX {result.get('jax_version')}, "
             f"{result.get('jax_backend')}); workload: template {result.get('template')}, "
             f"{result.get('particles')} particles, {result.get('size')}x{result.get('size')}"]
    for key, label in labels.items():
        if key in result:
            lines.append(f"  {label:<42} {result[key]}")
    if "gl_renderer" in result:
        lines.append(f"  OpenGL: {result['gl_renderer']}; {result.get('gl_particles')} particles, "
                     f"{result.get('gl_specular_points')} specular points, template {result.get('gl_template')}")
    return "\n".join(lines)
