"""The web viewer (``diffhair view STYLE --web [--port P]``): a static page that loads the style's
.glb export (skinned hair with VRMC_springBone and MToon) with three.js and @pixiv/three-vrm,
frames it as ``diffhair render`` does, orbits, and sways in a wind.

The page's files live in this package (``index.html``, ``viewer.js``, and ``vendor/``: three.js
and three-vrm's module builds from npm, see ``vendor/README.md``); the style's files
(``hair.glb``, ``config.json``) are made in memory and served beside them from 127.0.0.1.
"""

from __future__ import annotations

import json
import tempfile
import threading
from functools import partial
from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import numpy as np

from ..camera import head_camera
from ..errors import DiffhairError
from ..style import Style

PAGE = Path(__file__).parent
#: The page's background (sRGB), the GL renderer's default backdrop.
BACKGROUND = (0.85, 0.9, 0.95)
#: three.js's directional light intensity under which MToon's lit colour is the ramp's lit tone
#: (three.js's lights are physical: a Lambertian surface returns 1/pi of the light).
LIGHT_INTENSITY = float(np.pi)
_TYPES = {".html": "text/html; charset=utf-8", ".js": "text/javascript; charset=utf-8", ".json": "application/json",
          ".glb": "model/gltf-binary"}


def page_config(style: Style, width: int, height: int, wind: bool = True) -> dict:
    """The view of ``diffhair render`` (its default framing) in the exported file's frame:
    metres, the head's centre at the origin (diffhair.export.gltf.Frame)."""
    from ..export.gltf import Frame

    camera = head_camera(width, height, head_center=style.head_center, head_radius=style.head_radius)
    frame = Frame.metres(style)
    light = np.asarray(style.shading.light_direction, np.float64)
    return {"width": width, "height": height, "wind": wind, "background": list(BACKGROUND),
            "light_direction": [*map(float, light / np.linalg.norm(light))], "light_intensity": LIGHT_INTENSITY,
            "camera": {"rotation": np.asarray(camera.rotation, np.float64).tolist(),
                       "eye": [*map(float, frame.point(np.asarray(camera.eye)))],
                       "focal": [*map(float, np.asarray(camera.focal))],
                       "principal": [*map(float, np.asarray(camera.principal))]}}


def site(style: Style, width: int, height: int, wind: bool = True) -> dict[str, bytes]:
    """The style's own files of the page, by their path on the server."""
    from ..export import export_glb

    with tempfile.TemporaryDirectory(prefix="diffhair-web-") as scratch:
        glb = Path(scratch) / "hair.glb"
        export_glb(style, glb)
        data = glb.read_bytes()
    return {"/hair.glb": data, "/config.json": json.dumps(page_config(style, width, height, wind)).encode()}


class _Handler(SimpleHTTPRequestHandler):
    """The package's page files, and the style's from memory; nothing else."""

    def __init__(self, *args, files: dict[str, bytes], **kwargs):
        self.files = files
        super().__init__(*args, directory=str(PAGE), **kwargs)

    def do_GET(self):  # noqa: N802 (http.server's name)
        path = self.path.split("?", 1)[0]
        path = "/index.html" if path == "/" else path
        if path in self.files:
            body = self.files[path]
        elif path in ("/index.html", "/viewer.js") or path.startswith("/vendor/") and ".." not in path:
            file = PAGE / path.lstrip("/")
            if not file.is_file():
                self.send_error(404)
                return
            body = file.read_bytes()
        else:
            self.send_error(404)
            return
        self.send_response(200)
        self.send_header("Content-Type", _TYPES.get(Path(path).suffix, "application/octet-stream"))
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.end_headers()
        self.wfile.write(body)

    def log_message(self, format, *args):  # quiet: the CLI prints the address once
        pass


def serve(style: Style, width: int = 768, height: int = 768, port: int = 0, wind: bool = True) -> ThreadingHTTPServer:
    """Start serving the page on 127.0.0.1 (``port`` 0: a free one) in a background thread;
    ``server.server_address`` says where, ``server.shutdown()`` and ``server_close()`` stop it."""
    try:
        server = ThreadingHTTPServer(("127.0.0.1", port), partial(_Handler, files=site(style, width, height, wind)))
    except OSError as e:
        raise DiffhairError(f"--port {port}: cannot listen there ({e.strerror or e})") from None
    server.daemon_threads = True
    threading.Thread(target=server.serve_forever, daemon=True).start()
    return server


def view_web(style: Style, width: int, height: int, port: int) -> int:
    """``diffhair view --web``: serve until interrupted."""
    server = serve(style, width, height, port)
    host, bound = server.server_address[:2]
    print(f"serving the viewer at http://{host}:{bound}/ (Ctrl-C stops)", flush=True)
    try:
        threading.Event().wait()
    except KeyboardInterrupt:
        pass
    finally:
        server.shutdown()
        server.server_close()
    return 0
