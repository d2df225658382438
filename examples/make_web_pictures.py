"""The picture docs/export.md shows: for each template, the GL render beside the web viewer's
rest pose and a frame in the wind (three.js and three-vrm in headless Chromium, as
tests/test_web.py drives it: node, playwright-core in .ci/node and Debian's chromium).

    python examples/make_web_pictures.py [--out docs/images/web-viewer.png]
"""

import argparse
import os
import subprocess
import tempfile
from pathlib import Path

import numpy as np
from PIL import Image

from diffhair import build, head_camera, template
from diffhair.gl import GLRenderer
from diffhair.web import BACKGROUND, serve

ROOT = Path(__file__).resolve().parents[1]
SIZE = 384


def _browse(url: str, out: Path) -> None:
    env = {**os.environ, "NODE_PATH": str(ROOT / ".ci" / "node" / "node_modules")}
    subprocess.run(["node", str(ROOT / "tests" / "web_view.js"), url, str(out)], check=True, env=env)


def row(name: str) -> np.ndarray:
    style = template(name)
    layout, hair, shading = build(style)
    camera = head_camera(SIZE, SIZE, head_center=style.head_center, head_radius=style.head_radius)
    c = np.asarray(GLRenderer(layout, SIZE, SIZE).render(hair, shading, camera).composite)
    gl = c[..., :3] * c[..., 3:] + (1 - c[..., 3:]) * np.asarray(BACKGROUND)
    server = serve(style, SIZE, SIZE)
    host, port = server.server_address[:2]
    shots = []
    try:
        with tempfile.TemporaryDirectory() as tmp:
            for query, shot in (("?still", "first.png"), ("", "second.png")):
                _browse(f"http://{host}:{port}/{query}", Path(tmp))
                shots.append(np.asarray(Image.open(Path(tmp) / shot).convert("RGB")))
    finally:
        server.shutdown()
        server.server_close()
    return np.concatenate([np.rint(gl * 255).astype(np.uint8), *shots], axis=1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "images" / "web-viewer.png")
    a = ap.parse_args()
    Image.fromarray(np.concatenate([row(n) for n in ("bob", "long")], axis=0)).save(a.out)
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
