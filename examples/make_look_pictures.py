"""The before/after sheets of docs/pipeline.md ("Locks that look drawn"): each scene rendered by
this checkout and by an older one, side by side.

    git worktree add /tmp/before b4164e4
    python examples/make_look_pictures.py --before /tmp/before [--out docs/images/look]

The older checkout renders the same scenes in a subprocess (``--render DIR``), so the scenes use
only the API both versions have. Without ``--before`` only the "after" half is made.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

SIZE = 512


def three_strands(link_distance: float = 0.6):
    """Three bulging locks side by side, lit from the front: one highlight point on each, linked
    into one strip (none linked when ``link_distance`` is tiny)."""
    from diffhair import Style
    from diffhair.style import Shading, Specular, Strand

    s = np.linspace(0.0, 1.0, 6)
    strands = [Strand(np.stack([np.full(6, x), 0.9 - 1.5 * s, 1.25 + 0.4 * np.sin(np.pi * s)], axis=1), 0.4, 1)
               for x in (-0.36, 0.0, 0.36)]
    spec = Specular(weight=0.5, shininess=8.0, threshold=0.83, merge_distance=0.3, link_distance=link_distance,
                    strip_width=0.35)
    return Style("three", strands, particles=150, specular_ratio=0.5,
                 shading=Shading(light_direction=(0.0, 0.35, 1.0), specular=spec))


def _scenes():
    """(name, style, size, camera keywords, layers to show) for every point of the sheet."""
    from diffhair import Style, template
    from diffhair.style import Shading, Strand, Tones

    def scaled(style, k):
        return style.replace(strands=[Strand(s.points, s.width * k, s.level) for s in style.strands])

    s = np.linspace(0.0, 1.0, 7)
    wide = np.stack([0.15 * np.sin(2.5 * s), 0.95 - 1.5 * s, 1.2 + 0.45 * np.sin(np.pi * s)], axis=1)
    tones = Shading(light_direction=(0.8, 0.9, 0.35), hair_tones=Tones([0.35], [(0.2, 0.2, 0.5), (0.5, 0.5, 0.9)]))
    sparse = np.stack([np.zeros(6), np.linspace(0.9, -1.1, 6), np.full(6, 1.4)], axis=1)
    t = np.linspace(0.0, 1.0, 4)[:, None]
    cross = [Strand(np.array([-0.7, 0.95, 1.1]) + t * np.array([1.0, -1.4, 0.0]), 0.4, 1),
             Strand(np.array([[0.0, 0.98, 2.0], [0.0, 1.25, 1.95], [0.0, 1.5, 1.9]]), 0.08, 1),
             Strand(np.array([0.7, 0.95, 2.9]) + t * np.array([-1.0, -1.4, 0.0]), 0.4, 1)]
    spiky = template("spiky")
    centre = np.asarray(spiky.head_center)
    spikes = []
    for st in spiky.strands:  # every strand straight out of the scalp from its root
        p = np.asarray(st.points)
        out = (p[0] - centre) / np.linalg.norm(p[0] - centre)
        length = np.linalg.norm(np.diff(p, axis=0), axis=1).sum()
        spikes.append(Strand(p[0] + out * np.linspace(0.0, length, len(p))[:, None], st.width, st.level))
    return [
        ("beads", scaled(template("long"), 0.4), SIZE, dict(yaw_deg=15.0), "composite"),
        ("balloons", Style("one", [Strand(sparse, 0.5, 1)], particles=10), 256, {}, "composite"),
        ("tones", Style("wide", [Strand(wide, 0.7, 1)], particles=60, shading=tones), 256, {}, "diffuse"),
        ("boundaries", Style("x", cross, particles=120), 256, {}, "composite"),
        ("lone_marks", three_strands(link_distance=0.01), 256, {}, "highlight"),
        ("radial", spiky.replace(strands=spikes), SIZE, dict(yaw_deg=20.0), "composite"),
    ]


def _picture(layers, what: str) -> np.ndarray:
    if what == "highlight":  # the highlight in black over the hair's silhouette in grey
        hl, cov = np.asarray(layers.highlight), np.asarray(layers.coverage)
        grey = 1.0 - 0.25 * cov - 0.75 * hl
        return np.repeat(grey[..., None], 3, axis=-1)
    if what == "diffuse":  # the tones with the ink on top, on white
        cov, ink = np.asarray(layers.coverage)[..., None], np.asarray(layers.outline)[..., None]
        return (np.asarray(layers.diffuse) * cov + (1.0 - cov)) * (1.0 - ink)
    rgba = np.asarray(layers.composite)
    return rgba[..., :3] * rgba[..., 3:] + (1.0 - rgba[..., 3:])


def render(out: Path) -> None:
    """Render every scene with the diffhair that is importable, GL and JAX (hard), as .npy."""
    from diffhair import build, head_camera
    from diffhair.gl import GLRenderer, headless_context
    from diffhair.render import Renderer, Sharpness

    out.mkdir(parents=True, exist_ok=True)
    ctx = headless_context()
    for name, style, size, view, what in _scenes():
        layout, hair, shading = build(style)
        camera = head_camera(size, size, head_center=style.head_center, head_radius=style.head_radius, **view)
        gl = GLRenderer(layout, size, size, ctx=ctx)
        np.save(out / f"{name}.gl.npy", _picture(gl.render(hair, shading, camera), what).astype(np.float32))
        gl.release()
        layers = Renderer(layout, size, size)(hair, shading, camera, Sharpness.hard())
        np.save(out / f"{name}.jax.npy", _picture(layers, what).astype(np.float32))
    np.save(out / "threshold.npy", _threshold_sweep())


def _threshold_sweep() -> np.ndarray:
    """The highlight layer's weighted sum at fitting sharpness against the specular threshold,
    across the band where samples enter the groups, three strands with one strip across them,
    float64: its derivative by autodiff and by central differences. Rows: threshold, value,
    grad, fd."""
    import equinox as eqx
    import jax
    import jax.numpy as jnp

    from diffhair import build, head_camera
    from diffhair.render import Renderer, Sharpness

    size = 64
    style = three_strands()
    with jax.enable_x64():
        layout, hair, shading = build(style, dtype=jnp.float64)
        camera = head_camera(size, size, dtype=jnp.float64)
        sharp = Sharpness.soft(jnp.float64)
        renderer = Renderer(layout, size, size)
        weights = jnp.asarray(np.random.default_rng(0).uniform(size=(size, size)))

        def value(thr):
            shaded = eqx.tree_at(lambda sh: sh.spec_threshold, shading, thr)
            return jnp.sum(renderer(hair, shaded, camera, sharp).highlight * weights)

        grad, rows, h = jax.grad(value), [], 1e-5
        for thr in np.linspace(0.70, 0.95, 51):
            thr = jnp.float64(thr)
            rows.append((thr, float(value(thr)), float(grad(thr)), float(value(thr + h) - value(thr - h)) / (2 * h)))
    return np.asarray(rows).T


def _sheet(after: Path, before: Path | None, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from diffhair.io import save_png

    out.mkdir(parents=True, exist_ok=True)
    for name, *_ in _scenes():
        cells = []
        for side in ([before] if before else []) + [after]:
            cells += [np.load(side / f"{name}.gl.npy"), np.load(side / f"{name}.jax.npy")]
        ink = np.any(np.stack(cells) < 0.98, axis=(0, 3))  # crop every cell to the content of all
        rows, cols = np.nonzero(ink.any(axis=1))[0], np.nonzero(ink.any(axis=0))[0]
        r0, r1 = max(rows[0] - 8, 0), rows[-1] + 9
        c0, c1 = max(cols[0] - 8, 0), cols[-1] + 9
        cells = [cell[r0:r1, c0:c1] for cell in cells]
        gap = np.ones((cells[0].shape[0], 6, 3), np.float32)
        row = cells[0]
        for cell in cells[1:]:
            row = np.concatenate([row, gap, cell], axis=1)
        save_png(out / f"{name}.png", np.clip(row, 0.0, 1.0))
    fig, axes = plt.subplots(1, 1 + bool(before), figsize=(4.2 * (1 + bool(before)), 3.0), squeeze=False)
    for ax, (label, side) in zip(axes[0], ([("before", before)] if before else []) + [("after", after)]):
        thr, value, grad, fd = np.load(side / "threshold.npy")
        ax.plot(thr, fd, "k-", label="finite difference")
        ax.plot(thr, grad, "r--", label="autodiff")
        ax.set(title=f"{label}: d(highlight) / d(threshold)", xlabel="specular threshold")
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "threshold.png", dpi=110)
    summary = {}
    for label, side in ([("before", before)] if before else []) + [("after", after)]:
        thr, value, grad, fd = np.load(side / "threshold.npy")
        summary[label] = {"max |grad - fd|": float(np.abs(grad - fd).max()), "max |fd|": float(np.abs(fd).max())}
    (out / "threshold.json").write_text(json.dumps(summary, indent=1) + "\n")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path("docs/images/look"))
    parser.add_argument("--before", type=Path, help="a checkout of the commit to compare with")
    parser.add_argument("--render", type=Path, help=argparse.SUPPRESS)  # render only, into this folder
    args = parser.parse_args()
    if args.render:
        render(args.render)
        return
    work = args.out / ".work"
    render(work / "after")
    before = None
    if args.before:
        before = (work / "before").resolve()
        env = dict(os.environ, PYTHONPATH=str(args.before.resolve()))
        subprocess.run([sys.executable, str(Path(__file__).resolve()), "--render", str(before)],
                       check=True, env=env, cwd=args.before)
    _sheet(work / "after", before, args.out)


if __name__ == "__main__":
    main()
