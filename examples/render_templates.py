"""Render every built-in template (composite, outline, highlight) into docs/images/.

    python examples/render_templates.py [--size 320]

These are the README's pictures; everything in them is made by diffhair's own code.
"""

import argparse
from pathlib import Path

import numpy as np

from diffhair import build, head_camera
from diffhair.io import save_png
from diffhair.render import Renderer
from diffhair.templates import TEMPLATES, template


def on_white(rgba: np.ndarray) -> np.ndarray:
    return rgba[..., :3] * rgba[..., 3:] + (1.0 - rgba[..., 3:])


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--size", type=int, default=320)
    parser.add_argument("--out", default=str(Path(__file__).parents[1] / "docs" / "images"))
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for name in TEMPLATES:
        layout, hair, shading = build(template(name))
        size = args.size
        renderer = Renderer(layout, size, size)
        views = []
        for yaw in (0.0, 35.0):
            layers = renderer(hair, shading, head_camera(size, size, yaw_deg=yaw))
            views.append(on_white(np.asarray(layers.composite)))
        front = renderer(hair, shading, head_camera(size, size))
        ink = 1.0 - np.repeat(np.asarray(front.outline)[..., None], 3, axis=-1)
        spec = np.repeat(np.asarray(front.highlight)[..., None], 3, axis=-1)
        row = np.concatenate([views[0], views[1], ink, 1.0 - spec * 0.8], axis=1)
        save_png(out / f"template_{name}.png", row)
        rows.append(row)
        print(f"rendered {name}")
    save_png(out / "templates.png", np.concatenate(rows, axis=0))


if __name__ == "__main__":
    main()
