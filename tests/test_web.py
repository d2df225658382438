"""The web viewer (issue 17, part 3): `diffhair view --web` serves a page that three.js and
three-vrm draw in headless Chromium (Debian's chromium driven by playwright-core, which .ci/run
installs): no console error, the rest pose draws the hair the GL renderer draws, and the springs
move it in the wind."""

import os
import shutil
import signal
import subprocess
import sys
import urllib.request

import numpy as np
import pytest
from PIL import Image

from diffhair import build, template
from diffhair.camera import head_camera
from diffhair.cli import main
from diffhair.style import save_style
from diffhair.web import BACKGROUND, serve

from .needs import missing
from .test_export import NODE_MODULES, ROOT

CHROMIUM = os.environ.get("CHROMIUM", "/usr/bin/chromium")


def _browse(url: str, out) -> dict:
    node = shutil.which("node")
    if node is None or not (NODE_MODULES / "playwright-core").is_dir() or not os.path.exists(CHROMIUM):
        missing(f"the browser test needs node, playwright-core in {NODE_MODULES} and {CHROMIUM} (.ci/run installs them)")
    r = subprocess.run([node, str(ROOT / "tests" / "web_view.js"), url, str(out)], capture_output=True, text=True,
                       env={**os.environ, "NODE_PATH": str(NODE_MODULES), "CHROMIUM": CHROMIUM}, timeout=300)
    assert r.returncode == 0, r.stderr
    import json

    return json.loads(r.stdout.strip().splitlines()[-1])


def _shot(path) -> np.ndarray:
    with Image.open(path) as im:
        return np.asarray(im.convert("RGB"), np.float64) / 255


def test_the_page_draws_the_hair_the_gl_renderer_draws_and_sways(tmp_path):
    from diffhair.gl import GLRenderer

    style = template("bob")
    server = serve(style, 512, 512)
    host, port = server.server_address[:2]
    try:
        still = _browse(f"http://{host}:{port}/?still", tmp_path)
        assert still["errors"] == [] and still["frames"] >= 3, still
        rest = _shot(tmp_path / "first.png")
        (tmp_path / "still.png").write_bytes((tmp_path / "first.png").read_bytes())
        windy = _browse(f"http://{host}:{port}/", tmp_path)
        assert windy["errors"] == [], windy
    finally:
        server.shutdown()
        server.server_close()
    assert rest.shape == (512, 512, 3)

    # The hair where the GL renderer draws it: pixels neither the backdrop nor a skin tone.
    layout, hair, shading = build(style)
    camera = head_camera(512, 512, head_center=style.head_center, head_radius=style.head_radius)
    gl_hair = np.asarray(GLRenderer(layout, 512, 512).render(hair, shading, camera).hair)[..., 3] > 0.5
    skin = np.asarray(style.shading.skin_tones.colors)
    web_hair = (np.abs(rest - BACKGROUND).max(-1) > 0.06) & (np.min([np.abs(rest - c).max(-1) for c in skin], 0) > 0.08)
    iou = (gl_hair & web_hair).sum() / (gl_hair | web_hair).sum()
    assert iou >= 0.9, iou
    # The lit tone of the ramp is on the screen (MToon's lit colour under the style's light).
    lit = np.asarray(style.shading.hair_tones.colors[-1])
    assert (np.abs(rest[web_hair] - lit).max(-1) < 0.05).mean() > 0.2

    # In the wind, two frames a second apart differ where the hair is.
    first, second = _shot(tmp_path / "first.png"), _shot(tmp_path / "second.png")
    moved = np.abs(first - second).max(-1) > 0.1
    assert moved.sum() > 500 and (moved & ~(gl_hair | web_hair)).sum() < moved.sum()


def test_view_web_serves_the_page_until_stopped(tmp_path):
    style = tmp_path / "bob.json"
    save_style(template("bob"), style)
    with subprocess.Popen([sys.executable, "-m", "diffhair.cli", "view", str(style), "--web", "--port", "0",
                           "--size", "256"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) as proc:
        _serve_and_stop(proc)


def _serve_and_stop(proc):
    try:
        line = proc.stdout.readline()
        assert line.startswith("serving the viewer at http://127.0.0.1:"), (line, proc.stderr.read() if proc.poll() else "")
        url = line.split()[4]
        with urllib.request.urlopen(url, timeout=30) as r:
            page = r.read().decode()
        assert "three-vrm" in page and "https://" not in page  # served from the package, no CDN
        for path in ("viewer.js", "config.json", "hair.glb", "vendor/three.module.js", "vendor/three.core.js",
                     "vendor/three-vrm.module.min.js", "vendor/addons/loaders/GLTFLoader.js"):
            with urllib.request.urlopen(url + path, timeout=30) as r:
                assert r.status == 200 and r.read(), path
        with pytest.raises(urllib.error.HTTPError) as refused:
            urllib.request.urlopen(url + "vendor/../../cli.py", timeout=30)
        refused.value.close()
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=60) == 0
    finally:
        if proc.poll() is None:
            proc.kill()


def test_view_web_bad_options_are_one_line_and_exit_2(tmp_path, capsys):
    style = tmp_path / "bob.json"
    save_style(template("bob"), style)
    for args, needle in ((["--frames", "3"], "--web serves a page"), (["--port", "70000"], "--port 70000")):
        assert main(["view", str(style), "--web", *args]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and needle in err[0], err
