"""Hostile inputs (SPEC 6, issue 5): files people send each other, through the command line and the
Python API. Every one is answered with one line and exit code 2 on the command line, a
``DiffhairError`` (a ``ValueError``) from the API, and nothing written half."""

import io
import json
import re
import struct
import subprocess
import sys
import time
import zlib
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from diffhair.cli import main
from diffhair.errors import DiffhairError, StyleError
from diffhair.fit import load_drawing, prepare_target
from diffhair.style import load_style, save_style, style_from_dict
from diffhair.templates import template

DRAWINGS = Path(__file__).resolve().parents[1] / "docs" / "drawings"
BOB_BOX = (151, 145, 361, 355)


def _cli(*args, cwd=None, preexec_fn=None):
    r = subprocess.run([sys.executable, "-m", "diffhair.cli", *map(str, args)], capture_output=True, text=True,
                       cwd=cwd, timeout=600, preexec_fn=preexec_fn)
    return r.returncode, r.stderr.strip().splitlines()


def _as_one_bound_by_permissions():
    """In the child, before it execs: give up the capabilities that let root write anywhere
    (CAP_DAC_OVERRIDE, CAP_DAC_READ_SEARCH), so a read-only folder is read-only to it too."""
    import ctypes

    libc = ctypes.CDLL(None, use_errno=True)
    for cap in (1, 2):
        if libc.prctl(24, cap, 0, 0, 0) != 0:  # PR_CAPBSET_DROP
            raise OSError(ctypes.get_errno(), "prctl(PR_CAPBSET_DROP)")


def _can_drop_root_write_rights() -> bool:
    r = subprocess.run([sys.executable, "-c", "pass"], preexec_fn=_as_one_bound_by_permissions, capture_output=True)
    return r.returncode == 0


def _one_line_exit_2(code, err, needle):
    assert code == 2, err
    # "diffhair: error:", or argparse's "diffhair fit: error:" for a malformed argument
    assert len(err) == 1 and re.match(r"diffhair( \w+)?: error: ", err[0]) and "Traceback" not in err[0], err
    assert needle in err[0], err


def _png_chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)


def _png(width: int, height: int, depth: int, color: int, rows: bytes | None) -> bytes:
    """A PNG written by hand: any header (a decompression bomb claims what it likes) and rows."""
    head = _png_chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, depth, color, 0, 0, 0))
    body = _png_chunk(b"IDAT", zlib.compress(rows)) if rows is not None else b""
    return b"\x89PNG\r\n\x1a\n" + head + body + _png_chunk(b"IEND", b"")


def _bad_images(tmp: Path) -> dict[str, tuple[Path, str]]:
    """name -> (file, what the message must say)."""
    png = (DRAWINGS / "bob.png").read_bytes()
    jpg = (DRAWINGS / "swept.jpg").read_bytes()
    files = {
        "empty.png": (b"", "cannot read the image"),
        "empty.jpg": (b"", "cannot read the image"),
        "truncated.png": (png[: len(png) // 2], "cannot read the image"),
        "truncated.jpg": (jpg[: len(jpg) // 3], "cannot read the image"),
        "text.png": (b"this is not a picture\n" * 20, "cannot read the image"),
        "bomb.png": (_png(100_000, 100_000, 8, 2, None), "the limit is 8192 px a side"),
        "gif.png": (_gif(), "unsupported image format GIF"),
    }
    out = {}
    for name, (data, needle) in files.items():
        (tmp / name).write_bytes(data)
        out[name] = (tmp / name, needle)
    return out


def _gif() -> bytes:
    buf = io.BytesIO()
    Image.new("P", (8, 8)).save(buf, format="GIF")
    return buf.getvalue()


# ----------------------------------------------------------------------------- images


def test_bad_images_raise_diffhair_errors_from_the_api(tmp_path):
    for name, (path, needle) in _bad_images(tmp_path).items():
        with pytest.raises(DiffhairError, match=needle) as e:
            load_drawing(path)
        assert isinstance(e.value, ValueError) and str(path) in str(e.value) and "\n" not in str(e.value), name


def test_bad_images_through_fit_are_one_line_and_write_nothing(tmp_path, capsys):
    for name, (path, needle) in _bad_images(tmp_path).items():
        for box in ([], ["--head-box", "151,145,361,355"]):  # the box makes fit read the header first
            out = tmp_path / f"out-{name}"
            code = main(["fit", str(path), "--out", str(out), *box])
            _one_line_exit_2(code, capsys.readouterr().err.strip().splitlines(), needle)
            assert not out.exists(), name  # the folder is made only once the drawing reads
    # The console script itself, once: the same line on stderr, no traceback.
    path, needle = _bad_images(tmp_path)["bomb.png"]
    _one_line_exit_2(*_cli("fit", path, "--out", tmp_path / "o"), needle)


def _rows(a: np.ndarray) -> bytes:
    """PNG scanlines (filter 0) of a big-endian array (h, w[, c])."""
    h = a.shape[0]
    flat = a.reshape(h, -1)
    return b"".join(b"\x00" + row.tobytes() for row in flat)


def test_16_bit_and_palette_pngs_read_like_their_8_bit_source(tmp_path):
    with Image.open(DRAWINGS / "bob.png") as im:
        rgb8 = np.asarray(im.convert("RGB"))
    h, w, _ = rgb8.shape
    rgb16 = (rgb8.astype(np.uint16) * 257).astype(">u2")
    gray8 = np.asarray(Image.fromarray(rgb8).convert("L"))
    cases = {
        "rgb16.png": _png(w, h, 16, 2, _rows(rgb16)),
        "gray16.png": _png(w, h, 16, 0, _rows((gray8.astype(np.uint16) * 257).astype(">u2"))),
    }
    buf = io.BytesIO()
    Image.fromarray(rgb8).quantize(colors=64).save(buf, format="PNG")  # a palette ("P") PNG
    cases["palette.png"] = buf.getvalue()
    want = prepare_target(load_drawing(DRAWINGS / "bob.png"), "color", BOB_BOX, size=128)
    for name, data in cases.items():
        (tmp_path / name).write_bytes(data)
        rgb = load_drawing(tmp_path / name)
        assert rgb.shape == (h, w, 3) and rgb.dtype == np.float64 and 0 <= rgb.min() and rgb.max() <= 1, name
        if name == "gray16.png":
            np.testing.assert_allclose(rgb[..., 0], gray8 / 255.0, atol=1e-6)
            continue
        got = prepare_target(rgb, "color", BOB_BOX, size=128)
        agree = np.mean((got.labels == want.labels))
        assert agree > 0.99, (name, agree)


# ----------------------------------------------------------------------------- style files


def _style_dict() -> dict:
    from diffhair.style import style_to_dict

    return json.loads(json.dumps(style_to_dict(template("bob"))))


def _hostile_styles() -> dict[str, tuple[bytes, str]]:
    """name -> (file bytes, what the message must say)."""
    d = _style_dict()

    def edit(fn):
        e = json.loads(json.dumps(d))
        fn(e)
        return json.dumps(e).encode()

    def put(path, value):
        def fn(e):
            *head, last = path
            for k in head:
                e = e[k]
            e[last] = value
        return fn

    def drop(path):
        def fn(e):
            *head, last = path
            for k in head:
                e = e[k]
            del e[last]
        return fn

    n = 10_000
    return {
        "wrong type: strands": (edit(put(["strands"], "many")), "strands: expected a list, got the string"),
        "wrong type: radius": (edit(put(["head", "radius"], "1.0")), "head.radius: expected a number"),
        "wrong type: point": (edit(put(["strands", 0, "points", 1], {"x": 1})), "strands[0].points"),
        "wrong type: bool": (edit(put(["model", "particles"], True)), "model.particles: expected an integer"),
        "wrong type: top": (b"[1, 2, 3]", "expected an object"),
        "missing: head": (edit(drop(["head"])), "head: missing"),
        "missing: points": (edit(drop(["strands", 3, "points"])), "strands[3].points: missing"),
        "missing: everything": (b"{}", "format"),
        "NaN": (edit(put(["strands", 0, "points", 0, 1], "__nan__")).replace(b'"__nan__"', b"NaN"),
                "NaN is not allowed"),
        "Infinity": (edit(put(["shading", "zigzag"], "__inf__")).replace(b'"__inf__"', b"Infinity"),
                     "Infinity is not allowed"),
        "-Infinity": (edit(put(["head", "radius"], "__inf__")).replace(b'"__inf__"', b"-Infinity"),
                      "-Infinity is not allowed"),
        "huge number": (edit(put(["head", "radius"], 1e308 * 10 if False else 1e300)), "head.radius"),
        "1e7 strands": (edit(put(["strands"], "__big__")).replace(b'"__big__"', b"[" + b",".join([b"0"] * 10**7) + b"]"),
                        "strands: at most 4096 strands, got 10000000"),
        "1e7 numbers in a point": (edit(put(["strands", 0, "points"], "__big__")).replace(
            b'"__big__"', b"[[" + b",".join([b"0"] * 10**7) + b"]]"), "strands[0].points"),
        "nesting 10000 deep": (b"[" * n + b"]" * n, "nested too deeply"),
        "nesting in a field": (edit(put(["name"], "__deep__")).replace(b'"__deep__"', b"[" * n + b"]" * n),
                               "nested too deeply"),
        "unknown version": (edit(put(["version"], 99)), "version: this diffhair reads versions 1, 2, got 99"),
        "unknown format": (edit(put(["format"], "blender-hair")), "format: expected"),
        "one point": (edit(lambda e: e["strands"][2].update(points=e["strands"][2]["points"][:1])),
                      "strands[2].points: needs at least 2 points, got 1"),
        "coincident points": (edit(lambda e: e["strands"][1].update(points=[[0.1, 1.2, 0.3]] * 4)),
                              "strands[1].points: all points coincide"),
        "non-UTF-8": (b'{"name": "\xff\xfe bad"}', "not UTF-8"),
        "binary junk": (bytes(range(256)) * 4, "not UTF-8"),
        "empty file": (b"", "not valid JSON"),
        "truncated": (json.dumps(d).encode()[:500], "not valid JSON"),
    }


@pytest.fixture(scope="module")
def hostile_style_files(tmp_path_factory):
    folder = tmp_path_factory.mktemp("hostile-styles")
    files = {}
    for i, (name, (data, needle)) in enumerate(_hostile_styles().items()):
        path = folder / f"style-{i:02d}.json"
        path.write_bytes(data)
        files[name] = (path, needle)
    return files


def test_hostile_style_files_raise_style_errors_from_the_api(hostile_style_files):
    for name, (path, needle) in hostile_style_files.items():
        with pytest.raises(StyleError) as e:
            load_style(path)
        msg = str(e.value)
        assert isinstance(e.value, ValueError) and needle in msg and "\n" not in msg, (name, msg)
        assert len(msg) < 400, (name, msg)  # the message quotes no megabytes of input


def test_hostile_style_files_through_the_cli_are_one_line(hostile_style_files, tmp_path, capsys):
    # In-process (main() is what the console script runs): 25 files x 4 commands in seconds.
    for name, (path, needle) in hostile_style_files.items():
        for command in (["render", path, "--out", tmp_path / "x.png", "--size", "64"],
                        ["export", path, "--out", tmp_path / "x.glb"],
                        ["animate", path, "--out", tmp_path / "x.gif", "--frames", "2"],
                        ["fit", DRAWINGS / "bob.png", "--out", tmp_path / "fit", "--init", path]):
            code = main([str(a) for a in command])
            _one_line_exit_2(code, capsys.readouterr().err.strip().splitlines(), needle)
        assert not any(tmp_path.iterdir()), name


def test_a_style_dictionary_is_checked_like_a_file():
    d = _style_dict()
    d["strands"][0]["points"][0] = [float("nan"), 0.0, 0.0]
    with pytest.raises(StyleError, match=r"strands\[0\].points\[0\]\[0\]: expected a finite number"):
        style_from_dict(d)


def test_partly_coincident_points_are_accepted_and_render_without_nan():
    from diffhair.gl import GLRenderer
    from diffhair.model import build, particles_jit

    d = _style_dict()
    pts = d["strands"][0]["points"]
    d["strands"][0]["points"] = [pts[0], pts[0], pts[1], pts[1], pts[2]]  # repeated control points
    style = style_from_dict(d)
    layout, hair, shading = build(style)
    parts = particles_jit(layout, hair)
    for field in ("position", "tangent", "normal", "width"):
        assert np.isfinite(np.asarray(getattr(parts, field))).all(), field
    from diffhair.camera import head_camera

    camera = head_camera(96, 96, head_center=style.head_center, head_radius=style.head_radius)
    gl = GLRenderer(layout, 96, 96)
    layers = gl.render(hair, shading, camera)
    gl.release()
    assert all(np.isfinite(getattr(layers, k)).all() for k in ("composite", "outline", "highlight", "depth"))


# ----------------------------------------------------------------------------- arguments and outputs


def test_a_head_box_outside_the_image(tmp_path, capsys):
    drawing = DRAWINGS / "bob.png"
    for box in ("400,400,900,900", "-10,0,100,100", "100,100,50,200", "0,0,4,4", "1,2,3", "a,b,c,d", "nan,0,1,1"):
        try:
            code = main(["fit", str(drawing), "--out", str(tmp_path / "o"), f"--head-box={box}"])
        except SystemExit as e:  # argparse's own errors exit from inside main
            code = e.code
        _one_line_exit_2(code, capsys.readouterr().err.strip().splitlines(), "--head-box")
    assert not (tmp_path / "o").exists()


def test_bad_options_are_one_line_before_anything_is_written(tmp_path, capsys):
    drawing = DRAWINGS / "bob.png"
    for argv, needle in ((["--seed", "-1"], "--seed -1"), (["--seed", str(2**32)], "--seed"),
                         (["--steps", "0"], "--steps 0"), (["--size", "8"], "--size 8")):
        code = main(["fit", str(drawing), "--out", str(tmp_path / "o"), *argv])
        _one_line_exit_2(code, capsys.readouterr().err.strip().splitlines(), needle)
    assert not (tmp_path / "o").exists()


def test_render_angles_must_be_finite_and_in_range(tmp_path, capsys):
    style = tmp_path / "bob.json"
    save_style(template("bob"), style)
    for backend in ("jax", "gl"):
        for argv in (["--yaw", "nan"], ["--yaw", "inf"], ["--yaw", "-inf"], ["--pitch", "90"], ["--pitch", "nan"],
                     ["--yaw", "ten"]):
            out = tmp_path / "r.png"
            try:
                code = main(["render", str(style), "--out", str(out), "--size", "32", "--backend", backend, *argv])
            except SystemExit as e:  # argparse's own errors exit from inside main
                code = e.code
            _one_line_exit_2(code, capsys.readouterr().err.strip().splitlines(), argv[0])
            assert not out.exists()


@pytest.mark.parametrize("damage", ["random bytes", "half a file", "meta a list", "meta without step",
                                    "step past its history", "planned for no steps", "history of strings"])
def test_a_damaged_checkpoint_is_one_line_on_resume(tmp_path, capsys, damage):
    """What --resume finds in checkpoint.npz is checked before any of it is used."""
    from diffhair.fit import FitOptions
    from diffhair.fit.checkpoint import CHECKPOINT

    out = tmp_path / "o"
    out.mkdir()
    good = {"fingerprint": FitOptions(head_box=BOB_BOX).fingerprint((DRAWINGS / "bob.png").read_bytes()),
            "template": "bob", "step": 2, "history": [{"total": 1.0}, {"total": 0.9}], "phase": "main",
            "planned": 2, "n_p": 1, "n_s": 1}
    meta = dict(good)
    if damage == "meta a list":
        meta = [1, 2]
    elif damage == "meta without step":
        del meta["step"]
    elif damage == "step past its history":
        meta["step"] = 5
    elif damage == "planned for no steps":
        meta["planned"] = 0
    elif damage == "history of strings":
        meta["history"] = ["a", "b"]
    buf = io.BytesIO()
    np.savez(buf, meta=np.frombuffer(json.dumps(meta).encode(), np.uint8), p0=np.zeros(3), s0=np.zeros(3))
    data = buf.getvalue()
    if damage == "random bytes":
        data = np.random.default_rng(0).bytes(2000)
    elif damage == "half a file":
        data = data[: len(data) // 2]
    (out / CHECKPOINT).write_bytes(data)
    code = main(["fit", str(DRAWINGS / "bob.png"), "--out", str(out), "--head-box", ",".join(map(str, BOB_BOX)),
                 "--resume"])
    _one_line_exit_2(code, capsys.readouterr().err.strip().splitlines(), "is not a diffhair checkpoint")


@pytest.mark.parametrize("code", [None, "0.1.0+000000000000"])
def test_a_checkpoint_of_other_code_is_refused_on_resume(tmp_path, capsys, code):
    """A resumed fit is the uninterrupted one bit for bit only under the code that wrote the
    checkpoint: one from another version (or from before versions were recorded) is refused."""
    from diffhair.fit import FitOptions
    from diffhair.fit.checkpoint import CHECKPOINT

    out = tmp_path / "o"
    out.mkdir()
    fingerprint = FitOptions(head_box=BOB_BOX).fingerprint((DRAWINGS / "bob.png").read_bytes())
    if code is None:
        del fingerprint["code"]
    else:
        fingerprint["code"] = code
    meta = {"fingerprint": fingerprint, "template": "bob", "step": 2, "history": [{"total": 1.0}, {"total": 0.9}],
            "phase": "main", "n_p": 1, "n_s": 1}
    buf = io.BytesIO()
    np.savez(buf, meta=np.frombuffer(json.dumps(meta).encode(), np.uint8), p0=np.zeros(3), s0=np.zeros(3))
    (out / CHECKPOINT).write_bytes(buf.getvalue())
    code = main(["fit", str(DRAWINGS / "bob.png"), "--out", str(out), "--head-box", ",".join(map(str, BOB_BOX)),
                 "--resume"])
    _one_line_exit_2(code, capsys.readouterr().err.strip().splitlines(), "another version of diffhair")


def _resume_from(out, meta, *args) -> int:
    """``fit --resume`` of bob.png from a checkpoint of ``meta`` and one-element arrays."""
    from diffhair.fit.checkpoint import CHECKPOINT

    buf = io.BytesIO()
    np.savez(buf, meta=np.frombuffer(json.dumps(meta).encode(), np.uint8), p0=np.zeros(3), s0=np.zeros(3))
    (out / CHECKPOINT).write_bytes(buf.getvalue())
    return main(["fit", str(DRAWINGS / "bob.png"), "--out", str(out), "--head-box", ",".join(map(str, BOB_BOX)),
                 "--resume", *args])


@pytest.mark.parametrize("planned, done", [(40, 10), (20, 40)])
def test_resuming_with_fewer_steps_than_the_checkpoint_is_refused(tmp_path, capsys, planned, done):
    """A fit continues with as many steps as it was started with, or more (the extra ones at
    the schedule's end); fewer would be another fit, neither the started one nor a fresh one."""
    from diffhair.fit import FitOptions

    out = tmp_path / "o"
    out.mkdir()
    meta = {"fingerprint": FitOptions(head_box=BOB_BOX).fingerprint((DRAWINGS / "bob.png").read_bytes()),
            "template": "bob", "step": done, "history": [{"total": 1.0}] * done, "phase": "main",
            "planned": planned, "n_p": 1, "n_s": 1}
    code = _resume_from(out, meta, "--steps", "30")
    _one_line_exit_2(code, capsys.readouterr().err.strip().splitlines(), "give --steps 40 or more")


def test_a_checkpoint_without_the_initial_shape_is_refused_on_resume(tmp_path, capsys):
    """The checkpoint keeps the initial shape as growth left it (the offsets are from it): one
    without it cannot be resumed to the uninterrupted fit."""
    from diffhair.fit import FitOptions

    out = tmp_path / "o"
    out.mkdir()
    meta = {"fingerprint": FitOptions(head_box=BOB_BOX).fingerprint((DRAWINGS / "bob.png").read_bytes()),
            "template": "bob", "step": 2, "history": [{"total": 1.0}] * 2, "phase": "main", "planned": 2,
            "n_p": 1, "n_s": 1}
    code = _resume_from(out, meta, "--steps", "30")
    _one_line_exit_2(code, capsys.readouterr().err.strip().splitlines(), "does not hold this model's initial shape")


def test_the_code_version_follows_the_source(tmp_path):
    import diffhair
    from diffhair.fit.options import code_version, source_hash

    a, b = tmp_path / "a", tmp_path / "b"
    for folder in (a, b):
        (folder / "gl").mkdir(parents=True)
        (folder / "x.py").write_text("x = 1\n")
        (folder / "gl" / "y.frag").write_text("void main() {}\n")
        (folder / "notes.txt").write_text(str(folder))  # not source: not hashed
    assert source_hash(a) == source_hash(b)
    (b / "gl" / "y.frag").write_text("void main() { }\n")
    assert source_hash(a) != source_hash(b)
    version, digest = code_version().split("+")
    assert version == diffhair.__version__ and len(digest) == 12


def test_unwritable_output_folders(tmp_path):
    style = tmp_path / "s.json"
    save_style(template("bob"), style)
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    drawing = DRAWINGS / "bob.png"
    cases = [
        (["render", style, "--out", blocker / "x.png"], "a-file"),
        (["render", style, "--out", tmp_path / "missing" / "x.png"], "does not exist"),
        (["export", style, "--out", blocker / "x.glb"], "a-file"),
        (["animate", style, "--out", blocker / "x.gif", "--frames", "2"], "a-file"),
        (["templates", "--export", "bob", blocker / "x.json"], "a-file"),
        (["fit", drawing, "--out", blocker / "sub"], "--out"),
    ]
    for args, needle in cases:
        code, err = _cli(*args)
        _one_line_exit_2(code, err, needle)
    assert blocker.read_text() == "not a folder"


def test_an_output_that_cannot_be_written_is_refused_before_any_work(tmp_path, monkeypatch, capsys):
    """A mistyped --out is said at once, not after a render, an animation or a fit's preparation
    has run (which for a fit or an MP4 is minutes): the work itself is never started here."""
    import diffhair.animate
    import diffhair.fit.run
    import diffhair.fit.source
    import diffhair.model
    import diffhair.style

    def never(*args, **kwargs):
        raise AssertionError("work started before the output was checked")

    style = tmp_path / "s.json"
    save_style(template("bob"), style)
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    for module, name in ((diffhair.model, "build"), (diffhair.animate, "build"), (diffhair.fit.run, "open_source"),
                         (diffhair.fit.source, "open_source")):
        monkeypatch.setattr(module, name, never)
    cases = [["render", style, "--out", blocker / "x.png"], ["animate", style, "--out", blocker / "x.gif"],
             ["fit", DRAWINGS / "bob.png", "--out", blocker / "sub" / "deeper"],
             ["segment", DRAWINGS / "bob.png", "--out", tmp_path / "m.png", "--sheet", blocker / "s.png"]]
    for args in cases:
        code = main([str(a) for a in args])
        _one_line_exit_2(code, capsys.readouterr().err.strip().splitlines(), f"{blocker} is not a folder")
    monkeypatch.setattr(diffhair.style, "load_style", never)  # export reads the style first of its work
    _one_line_exit_2(main(["export", str(style), "--out", str(tmp_path / "gone" / "x.glb")]),
                     capsys.readouterr().err.strip().splitlines(), "does not exist")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a-file", "s.json"]  # nothing made on the way


def test_read_only_output_folders(tmp_path):
    """A folder the user may not write to. Root writes anywhere, and CI runs as root: there the
    commands run without the capabilities that allow it, as a user's would."""
    import os

    preexec = None
    if os.geteuid() == 0:
        if not _can_drop_root_write_rights():
            from tests.needs import missing

            missing("running as root without CAP_SETPCAP: cannot make a folder read-only to the commands")
        preexec = _as_one_bound_by_permissions
    style = tmp_path / "s.json"
    save_style(template("bob"), style)
    locked = tmp_path / "locked"
    locked.mkdir(mode=0o500)
    (locked / "old").mkdir(mode=0o500)
    for args in (["render", style, "--out", locked / "x.png"], ["export", style, "--out", locked / "x.glb"],
                 ["templates", "--export", "bob", locked / "x.json"], ["fit", DRAWINGS / "bob.png", "--out", locked / "sub"],
                 ["fit", DRAWINGS / "bob.png", "--out", locked / "old"]):
        code, err = _cli(*args, preexec_fn=preexec)
        _one_line_exit_2(code, err, "locked")
    assert sorted(p.name for p in locked.iterdir()) == ["old"] and not any((locked / "old").iterdir())


def test_a_full_disk_leaves_no_half_written_file(tmp_path, monkeypatch, capsys):
    """ENOSPC in the middle of writing (what a full disk does): one line, exit 2, the file that
    was there before is untouched and no temporary file is left."""
    import os

    style = tmp_path / "s.json"
    save_style(template("bob"), style)
    out = tmp_path / "x.png"
    out.write_bytes(b"the previous picture")
    real_fsync = os.fsync

    def full(fd):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "fsync", full)
    assert main(["render", str(style), "--out", str(out), "--size", "64"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "No space left on device" in err[0]
    monkeypatch.setattr(os, "fsync", real_fsync)
    assert out.read_bytes() == b"the previous picture"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.json", "x.png"]


# ----------------------------------------------------------------------------- limits (docs/limits.md)


def test_drawings_over_the_analysis_side_are_downscaled_and_said_so(tmp_path, monkeypatch):
    import diffhair.fit.run as fit_run
    from diffhair.fit import FitOptions, fit

    rgb = load_drawing(DRAWINGS / "bob.png", max_side=128)
    assert rgb.shape == (128, 128, 3)
    full = load_drawing(DRAWINGS / "bob.png")
    box = full.reshape(128, 4, 128, 4, 3).mean(axis=(1, 3))  # the box filter, by hand
    assert np.abs(rgb - box).max() < 2.5 / 255

    monkeypatch.setattr(fit_run, "ANALYSIS_SIDE", 256)
    lines = []
    # The options of tests/test_faults.py's fits (their compiled steps are in the shared cache).
    result = fit(DRAWINGS / "bob.png", tmp_path, FitOptions(head_box=BOB_BOX, template="bob", steps=2, size=96),
                 progress=False, log=lines.append)
    assert any("512x512 is over 256 px a side" in line and "at 256x256" in line for line in lines), lines
    assert result.report["drawing_size"] == [512, 512] and result.report["output_size"] == [256, 256]
    with Image.open(tmp_path / "render.png") as im:
        assert im.size == (256, 256)
    assert result.report["hair_iou"] > 0.5  # the head box was scaled with the drawing


def test_the_jax_renderer_refuses_sizes_past_its_memory_limit():
    from diffhair.model import build
    from diffhair.render import Renderer

    layout, _, _ = build(template("bob"))
    with pytest.raises(DiffhairError, match="pixel limit"):
        Renderer(layout, 4097, 4096)


def test_render_past_a_backends_limit_is_one_line(tmp_path, capsys):
    style = tmp_path / "s.json"
    save_style(template("bob"), style)
    for backend, needle in (("jax", "pixel limit"), ("gl", "GiB of render targets")):
        assert main(["render", str(style), "--out", str(tmp_path / "x.png"), "--size", "8192",
                     "--backend", backend]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and needle in err[0], err
    assert not (tmp_path / "x.png").exists()


def test_the_largest_style_accepted_saves_and_loads_back(tmp_path):
    from diffhair.style import MAX_FILE_BYTES, MAX_PARTICLES, MAX_POINTS_PER_STRAND, MAX_STRANDS, Strand

    rng = np.random.default_rng(0)
    base = template("long")
    t = np.linspace(0.0, 1.0, MAX_POINTS_PER_STRAND)[:, None]
    strands = []
    for i in range(MAX_STRANDS):
        a, b = (np.asarray(base.strands[i % len(base.strands)].points)[k] for k in (0, -1))
        strands.append(Strand(a + t * (b - a) + rng.normal(0.0, 1e-3, (MAX_POINTS_PER_STRAND, 3)), 0.05, 1))
    style = base.replace(strands=strands, particles=MAX_PARTICLES)
    path = tmp_path / "max.json"
    save_style(style, path)
    assert path.stat().st_size < MAX_FILE_BYTES
    back = load_style(path)
    assert len(back.strands) == MAX_STRANDS
    np.testing.assert_array_equal(back.strands[-1].points, strands[-1].points)


def test_running_out_of_memory_is_one_line(tmp_path, monkeypatch, capsys):
    import diffhair.export.gltf

    style = tmp_path / "s.json"
    save_style(template("bob"), style)

    def exhausted(*args, **kwargs):
        raise MemoryError

    monkeypatch.setattr(diffhair.export.gltf, "build", exhausted)
    assert main(["export", str(style), "--out", str(tmp_path / "x.glb")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["diffhair: error: out of memory running export (see docs/limits.md)"]


def test_an_xla_allocation_failure_is_one_line(tmp_path, capsys, monkeypatch):
    """What XLA raises when a buffer cannot be had: its runtime error with RESOURCE_EXHAUSTED
    (the real class and message: ``jnp.ones(1 << 34)`` under ``ulimit -v 6000000`` says this)."""
    import jax

    import diffhair.render

    style = tmp_path / "s.json"
    save_style(template("bob"), style)

    def exhausted(*args, **kwargs):
        raise jax.errors.JaxRuntimeError("RESOURCE_EXHAUSTED: Out of memory allocating 68719476736 bytes.")

    monkeypatch.setattr(diffhair.render, "Renderer", exhausted)
    assert main(["render", str(style), "--out", str(tmp_path / "x.png"), "--backend", "jax"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["diffhair: error: out of memory running render: RESOURCE_EXHAUSTED: Out of memory allocating "
                   "68719476736 bytes. (see docs/limits.md)"]
    # Other runtime errors are bugs, and keep their traceback.
    monkeypatch.setattr(diffhair.render, "Renderer", lambda *a, **k: (_ for _ in ()).throw(
        jax.errors.JaxRuntimeError("INTERNAL: something else")))
    with pytest.raises(jax.errors.JaxRuntimeError):
        main(["render", str(style), "--out", str(tmp_path / "x.png"), "--backend", "jax"])


def test_a_render_whose_plan_is_past_the_memory_limit_is_refused_in_one_line(tmp_path):
    """Strands 50 head radii wide (accepted by the format) make every splat cover the image: the
    JAX renderer's plan says how much that needs and refuses it, instead of growing past 6 GB."""
    data = json.loads(json.dumps(__import__("diffhair.style", fromlist=["style_to_dict"]).style_to_dict(template("long"))))
    for strand in data["strands"]:
        strand["width"] = 50.0
    wide = tmp_path / "wide.json"
    wide.write_text(json.dumps(data))
    out = tmp_path / "x.png"
    code, err = _cli("render", wide, "--out", out, "--backend", "jax", "--size", "512")
    _one_line_exit_2(code, err, "GiB limit (DIFFHAIR_MAX_GB)")
    assert not out.exists()
    # The same style at a size the limit allows renders, and the GL backend draws it at 512.
    assert _cli("render", wide, "--out", out, "--backend", "jax", "--size", "96")[0] == 0
    assert _cli("render", wide, "--out", out, "--backend", "gl", "--size", "512")[0] == 0


def test_a_fit_whose_step_would_not_fit_in_memory_is_refused_before_it_compiles(tmp_path, monkeypatch):
    """The fit estimates its step's memory from the plan (fit.optimise.gradient_bytes) and
    refuses a step over the limit in one line, before compiling it and before making its
    folder; the line says what size would fit."""
    from diffhair.fit.optimise import gradient_bytes  # noqa: F401  (the estimate the refusal is about)

    out = tmp_path / "o"
    monkeypatch.setenv("DIFFHAIR_MAX_GB", "0.004")
    start = time.perf_counter()
    code, err = _cli("fit", DRAWINGS / "bob.png", "--out", out, "--template", "bob", "--size", "96", "--steps", "2",
                     "--head-box", ",".join(map(str, BOB_BOX)))
    _one_line_exit_2(code, err, "over the 0.0 GiB limit (DIFFHAIR_MAX_GB); give a smaller --size (about")
    assert not out.exists() and time.perf_counter() - start < 120


@pytest.mark.slow
def test_the_gradient_memory_estimate_bounds_what_xla_allocates(tmp_path, monkeypatch):
    """gradient_bytes against XLA's own memory analysis of the compiled step (its temporary
    buffers and arguments), at two plans: the estimate is an upper bound, and not a loose one
    (docs/limits.md has the figures at 128 to 2,048 and with wide strands)."""
    import diffhair.fit.optimise as optimise
    from diffhair.fit import FitInterrupted, FitOptions, fit

    measured = []
    real = optimise._step_fn

    def measuring(config):
        step, adam = real(config)

        def first_call(*args):
            m = step.lower(*args).compile().memory_analysis()
            measured.append((optimise.gradient_bytes(config), m.temp_size_in_bytes + m.argument_size_in_bytes))
            raise KeyboardInterrupt  # measured: stop the fit

        return first_call, adam

    monkeypatch.setattr(optimise, "_step_fn", measuring)
    for size in (64, 96):  # the plans of tests/test_faults.py's fits: their compiles are in the shared cache
        with pytest.raises(FitInterrupted):
            fit(DRAWINGS / "bob.png", tmp_path / str(size), FitOptions(head_box=BOB_BOX, template="bob", steps=2,
                                                                      size=size), progress=False, log=lambda *_: None)
    assert len(measured) == 2
    for estimate, xla in measured:
        assert xla <= estimate <= 1.5 * xla, (estimate, xla)
