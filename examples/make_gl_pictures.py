"""The pictures of docs/realtime.md and the README: the GL and JAX renders of every template side
by side (with their hair-mask IoU and outline chamfer), and an animation.

    python examples/make_gl_pictures.py [--out docs/images/gl] [--size 320] [--frames 48]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from diffhair import build, head_camera, template
from diffhair.animate import render_animation
from diffhair.fit.metrics import chamfer, iou
from diffhair.gl import GLRenderer
from diffhair.io import save_png
from diffhair.render import Renderer, Sharpness
from diffhair.templates import TEMPLATES


def over_white(rgba: np.ndarray) -> np.ndarray:
    a = rgba[..., 3:]
    return rgba[..., :3] * a + (1.0 - a)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path("docs/images/gl"))
    parser.add_argument("--size", type=int, default=320, help="side of the parity renders, px")
    parser.add_argument("--frames", type=int, default=48, help="frames of each animation")
    args = parser.parse_args()
    size = args.size
    args.out.mkdir(parents=True, exist_ok=True)
    rows, scores = [], {}
    for name in TEMPLATES:
        style = template(name)
        layout, hair, shading = build(style)
        camera = head_camera(size, size, head_center=style.head_center, head_radius=style.head_radius, yaw_deg=15.0)
        gl = GLRenderer(layout, size, size)
        a = gl.render(hair, shading, camera)
        gl.release()
        b = Renderer(layout, size, size)(hair, shading, camera, Sharpness.hard())
        diff = np.abs(over_white(a.composite) - over_white(np.asarray(b.composite))).max(-1)
        heat = np.stack([np.ones_like(diff), 1.0 - diff, 1.0 - diff], axis=-1)  # red where they differ
        rows.append(np.concatenate([over_white(a.composite), over_white(np.asarray(b.composite)), heat], axis=1))
        scores[name] = {"hair_iou": round(iou(a.coverage > 0.5, np.asarray(b.coverage) > 0.5), 4),
                        "outline_chamfer_px": round(chamfer(a.outline > 0.5, np.asarray(b.outline) > 0.5), 3)}
        print(name, scores[name])
    save_png(args.out / "parity.png", np.concatenate(rows, axis=0))
    (args.out / "parity.json").write_text(json.dumps({"size": size, "yaw_deg": 15.0, "templates": scores}, indent=2))
    for motion, name in (("sway", "long"), ("wind", "spiky")):
        info = render_animation(template(name), args.out / f"{name}-{motion}.gif", frames=args.frames,
                                motion_name=motion, size=(256, 256))
        print(motion, info)


if __name__ == "__main__":
    main()
