"""Faults (issue 5): a fit stopped by SIGTERM or SIGINT at random moments leaves a loadable
checkpoint and a valid style.json, and --resume reaches the quality of an uninterrupted fit; a
crash in the middle of writing never leaves a truncated file."""

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from diffhair.errors import DiffhairError
from diffhair.io import atomic_write_bytes
from diffhair.style import load_style



def _fit_args(drawing) -> list[str]:
    """A fit of bob at half size (tests/scenes.py ``half_bob``), 40 steps at 96 px."""
    return ["fit", str(drawing.path), "--template", "bob", "--steps", "40", "--size", "96",
            "--head-box", drawing.box_arg]


def _fit(drawing, out: Path, *extra: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "diffhair.cli", *_fit_args(drawing), "--out", str(out), *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _report(out: Path) -> dict:
    return json.loads((out / "report.json").read_text())


@pytest.mark.slow
def test_fits_stopped_at_random_moments_resume_to_the_same_quality(tmp_path, half_bob):
    # Uninterrupted, and timed: it fills the compile cache, so each run below takes about its time
    # less its compiles (where the cache is off, every run compiles everything again). The fit is
    # deterministic, so "the same quality" is asked exactly.
    start = time.perf_counter()
    proc = _fit(half_bob, tmp_path / "whole")
    _, err = proc.communicate(timeout=900)
    assert proc.returncode == 0, err
    want = _report(tmp_path / "whole")
    cached = os.environ.get("DIFFHAIR_CACHE", "on").lower() not in ("", "0", "off", "none")  # diffhair.runtime
    took = time.perf_counter() - start - (want["compile_s"] if cached else 0.0)

    rng = np.random.default_rng(5)
    # Two moments (tests/fuzz_cli.py stops hundreds of runs at random moments of every phase).
    moments = [(signal.SIGTERM, rng.uniform(0.1, 0.95)), (signal.SIGINT, rng.uniform(0.1, 0.95))]
    resumed = []
    for k, (sig, fraction) in enumerate(moments):
        # A fit on a machine busier than during the timed run may finish before its moment: then
        # the moment is drawn again earlier (up to three tries), so the stop lands mid-fit.
        for attempt in range(3):
            out = tmp_path / f"cut{k}-{attempt}"
            proc = _fit(half_bob, out)
            time.sleep(fraction * took)
            proc.send_signal(sig)
            _, err = proc.communicate(timeout=900)
            case = f"{sig.name} at {fraction:.2f} of {took:.0f} s: rc {proc.returncode}, {err.strip()[-300:]}"
            assert "Traceback" not in err, case
            if proc.returncode != 0:
                break
            fraction *= 0.5  # it finished first
        if proc.returncode == 0:
            continue
        assert proc.returncode in (130, -sig), case  # -sig: the signal came before diffhair set its handler
        if not (out / "checkpoint.npz").exists():
            # Stopped before fitting began: nothing written, nothing half written.
            assert not out.exists() or not any(p for p in out.iterdir() if not p.name.startswith(".")), case
            continue
        load_style(out / "style.json")  # a valid style of the progress so far
        with np.load(out / "checkpoint.npz", allow_pickle=False) as z:
            meta = json.loads(bytes(z["meta"]).decode())
        assert 0 <= meta["step"] <= 40 and len(meta["history"]) == meta["step"], case
        proc = _fit(half_bob, out, "--resume")
        _, err = proc.communicate(timeout=900)
        assert proc.returncode == 0, err
        got = _report(out)
        assert got["steps"] == want["steps"] == 40, case
        # Deterministic, so exactly (test_an_interrupted_and_resumed_fit_is_the_uninterrupted_one_bit_for_bit)
        assert got["hair_iou"] == want["hair_iou"], (case, got["hair_iou"], want["hair_iou"])
        assert got["silhouette_chamfer_px"] == want["silhouette_chamfer_px"], case
        resumed.append((case, meta["step"]))
    print(f"uninterrupted {took:.0f} s; resumed: {resumed}")
    assert len(resumed) >= 1, resumed  # the moments are drawn so that most stops land mid-fit


@pytest.mark.slow
def test_a_fit_stopped_while_it_compiles_exits_130_even_when_signalled_twice(tmp_path, half_bob):
    # With no compile cache the first seconds are XLA compiles: a stop there left compile work
    # behind, and the interpreter's teardown crashed under it (exit 139 in 1 of 8 tries at 4 - 14 s
    # before the fix); a second SIGTERM while the process winds down gave 143 or a bare
    # KeyboardInterrupt.
    env = {**os.environ, "DIFFHAIR_CACHE": "off"}
    for k, moment in enumerate((7.0, 8.0, 9.0)):
        proc = subprocess.Popen([sys.executable, "-m", "diffhair.cli", *_fit_args(half_bob),
                                 "--out", str(tmp_path / str(k))],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
        time.sleep(moment)
        proc.send_signal(signal.SIGTERM)
        time.sleep(0.2)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=300)
        assert proc.returncode in (0, 130), (moment, proc.returncode, err[-300:])
        assert "Traceback" not in err, (moment, err[-300:])


def test_an_error_in_the_middle_of_writing_leaves_the_old_file(tmp_path, monkeypatch):
    target = tmp_path / "style.json"
    target.write_bytes(b"the previous version")
    real = os.fsync

    def crash(fd):
        raise OSError(5, "Input/output error")

    monkeypatch.setattr(os, "fsync", crash)
    with pytest.raises(DiffhairError, match="Input/output error"):
        atomic_write_bytes(target, b"x" * 1_000_000)
    monkeypatch.setattr(os, "fsync", real)
    assert target.read_bytes() == b"the previous version"
    assert [p.name for p in tmp_path.iterdir()] == ["style.json"]  # no temporary file left


WRITER = """
import sys, time
from pathlib import Path
import diffhair.io as dio
real = dio.os.fsync
def slow(fd):  # the data is in the temporary file; the rename has not happened
    print("writing", flush=True)
    time.sleep(60)
dio.os.fsync = slow
dio.atomic_write_bytes(Path(sys.argv[1]), b"new " * 4_000_000)
"""


def test_a_process_killed_in_the_middle_of_writing_leaves_the_old_file(tmp_path):
    target = tmp_path / "render.png"
    target.write_bytes(b"the previous version")
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(target)], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "writing"
    proc.kill()  # SIGKILL: no handler, no cleanup
    proc.wait(timeout=60)
    proc.stdout.close()
    assert target.read_bytes() == b"the previous version"
    # What a kill leaves is a hidden temporary file, never a truncated output.
    leftovers = [p.name for p in tmp_path.iterdir() if p.name != "render.png"]
    assert all(name.startswith(".render.png.") and name.endswith(".tmp") for name in leftovers), leftovers


def test_atomic_writes_never_touch_the_umask_and_give_the_usual_mode(tmp_path, monkeypatch):
    """Setting the umask to read it would leave it at 0 for a moment, for every thread."""
    import diffhair.io as dio

    def no(*_):
        raise AssertionError("os.umask called while writing")

    monkeypatch.setattr(os, "umask", no)
    path = tmp_path / "a.bin"
    atomic_write_bytes(path, b"data")
    assert path.read_bytes() == b"data"
    assert path.stat().st_mode & 0o777 == 0o666 & ~dio._UMASK


@pytest.mark.slow
def test_an_interrupted_and_resumed_fit_is_the_uninterrupted_one_bit_for_bit(tmp_path, half_bob):
    """The fit is deterministic, so resuming must not merely come close: the Adam state and the
    history are restored (and the renderer's capacities as they stood, so nothing is planned or
    compiled again), and the style written at the end is byte for byte the uninterrupted one's."""
    from diffhair.fit import FitInterrupted, FitOptions, fit

    options = FitOptions(head_box=half_bob.box, template="bob", steps=12, size=64)
    drawing = half_bob.path
    fit(drawing, tmp_path / "whole", options, progress=False, log=lambda *_: None)

    def stop_at_7(step, history):
        if step == 7:
            raise KeyboardInterrupt

    with pytest.raises(FitInterrupted):
        fit(drawing, tmp_path / "cut", options, progress=False, log=lambda *_: None, on_step=stop_at_7)
    with np.load(tmp_path / "cut" / "checkpoint.npz", allow_pickle=False) as z:
        meta = json.loads(bytes(z["meta"]).decode())
    assert meta["step"] == 7 and meta["config"]["width"] == 64
    fit(drawing, tmp_path / "cut", options, resume=True, progress=False, log=lambda *_: None)
    assert (tmp_path / "cut" / "style.json").read_bytes() == (tmp_path / "whole" / "style.json").read_bytes()
    style_12 = (tmp_path / "whole" / "style.json").read_bytes()
    whole, cut = _report(tmp_path / "whole"), _report(tmp_path / "cut")
    assert cut["loss_history"] == whole["loss_history"] and cut["hair_iou"] == whole["hair_iou"]

    # A finished fit extended by --resume with more steps continues from its checkpoint: the
    # same 12 steps, then 4 at the schedule's final settings, whichever way the 12 were reached.
    lines = []
    longer = dataclasses.replace(options, steps=16)
    fit(drawing, tmp_path / "whole", longer, resume=True, progress=False, log=lines.append)
    assert "resuming at step 12 of 16 (bob, 4 more than it was started with)" in lines
    fit(drawing, tmp_path / "cut", longer, resume=True, progress=False, log=lambda *_: None)
    extended = _report(tmp_path / "whole")
    assert extended["steps"] == 16 and {k: v[:12] for k, v in extended["loss_history"].items()} == whole["loss_history"]
    assert (tmp_path / "cut" / "style.json").read_bytes() == (tmp_path / "whole" / "style.json").read_bytes()
    assert (tmp_path / "whole" / "style.json").read_bytes() != style_12
