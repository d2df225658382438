"""``diffhair fit-batch`` (issue 18): manifests read as written, bad rows failing alone, a batch
fitted by local workers and by Ray with the same summary, an interrupted batch resumed to the
uninterrupted one, and no worker outliving the command."""

import csv
import importlib.util
import json
import os
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest
from PIL import Image

from diffhair.cli import main
from diffhair.fit.batch import TIMING_COLUMNS, BatchOptions, plan
from diffhair.fit.manifest import read_manifest

from tests.needs import missing

DRAWINGS = Path(__file__).resolve().parents[1] / "docs" / "drawings"
BOB_BOX = "151,145,361,355"
#: tests/test_faults.py's bit-for-bit fit (bob at half size, 64 px, 12 steps): its programs are shared.
SMALL = ["--template", "bob", "--steps", "12", "--size", "64"]


# ----------------------------------------------------------------------------- manifests


def test_a_csv_manifest_is_read_as_written(tmp_path):
    (tmp_path / "sub").mkdir()
    (tmp_path / "m.csv").write_text('path,head_box,mode,seed\n'
                                    f'bob.png,"{BOB_BOX}",,\n'
                                    '\n'
                                    'sub/bob.png,,lines,7\n'
                                    f'{tmp_path}/x.png,,,\n')
    jobs = read_manifest(tmp_path / "m.csv")
    assert [j.row for j in jobs] == [2, 4, 5]  # manifest lines, the header counted, the blank one skipped
    assert [j.path for j in jobs] == [str(tmp_path / "bob.png"), str(tmp_path / "sub" / "bob.png"),
                                      str(tmp_path / "x.png")]
    assert [j.name for j in jobs] == ["bob", "bob-2", "x"]  # one folder each, named after the drawing
    assert jobs[0].head_box == BOB_BOX and jobs[0].mode is None and jobs[0].seed is None
    assert jobs[1].mode == "lines" and jobs[1].seed == "7" and jobs[1].head_box is None


def test_a_json_lines_manifest_takes_boxes_as_lists_and_seeds_as_numbers(tmp_path):
    (tmp_path / "m.jsonl").write_text(json.dumps({"path": "a.png", "head_box": [1, 2, 30, 40], "seed": 3}) + "\n\n"
                                      + json.dumps({"path": "b.png", "hair_mask": "b.hair.png"}) + "\n"
                                      + json.dumps({"seed": 1}) + "\n")
    a, b, c = read_manifest(tmp_path / "m.jsonl")
    assert a.head_box == "1,2,30,40" and a.seed == "3" and a.row == 1
    assert b.hair_mask == str(tmp_path / "b.hair.png") and b.row == 3
    assert c.problem == "no path"  # the row fails alone


def test_a_folder_is_a_manifest_of_its_drawings(tmp_path):
    for name in ("b.png", "a.jpg", "a.hair.png", "a.lines.png", ".hidden.png", "notes.txt", "c.ora"):
        (tmp_path / name).write_bytes(b"")
    assert [Path(j.path).name for j in read_manifest(tmp_path)] == ["a.jpg", "b.png", "c.ora"]


@pytest.mark.parametrize("name, text, needle", [
    ("m.csv", "file,seed\na.png,1\n", "no 'path' column"),
    ("m.csv", "path,seeds\na.png,1\n", "unknown column 'seeds'"),  # misspelt: not silently the default
    ("m.csv", "path\n", "lists no drawings"),
    ("m.jsonl", '{"path": "a.png"}\n[1, 2]\n', "line 2: expected a JSON object"),
    ("m.jsonl", '{"path": "a.png"\n', "line 1: not JSON"),
    ("m.txt", "path\na.png\n", "expected a .csv or .jsonl manifest"),
])
def test_a_manifest_that_cannot_be_read_is_one_line_and_exit_2(tmp_path, capsys, name, text, needle):
    (tmp_path / name).write_text(text)
    assert main(["fit-batch", str(tmp_path / name), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("diffhair: error: ") and needle in err[0], err


def test_bad_batch_options_are_refused_before_any_fit(tmp_path, capsys):
    (tmp_path / "m.csv").write_text("path\nbob.png\n")
    for args, needle in ((["--workers", "0"], "--workers 0"), (["--steps", "0"], "--steps 0"),
                         (["--template", "curly"], "--template curly"), (["--ray", "auto", "--size", "8"], "--size 8")):
        assert main(["fit-batch", str(tmp_path / "m.csv"), "--out", str(tmp_path / "out"), *args]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and needle in err[0], err
    assert not (tmp_path / "out" / "bob").exists()


def test_rows_that_cannot_be_fitted_fail_alone_before_any_worker(tmp_path):
    Image.new("RGB", (64, 48), "white").save(tmp_path / "small.png")
    (tmp_path / "m.csv").write_text("path,head_box,mode,seed,hair_mask,template\n"
                                    "missing.png,,,,,\n"
                                    'small.png,"1,2,3",,,,\n'
                                    'small.png,"100,100,200,200",,,,\n'
                                    "small.png,,colour,,,\n"
                                    "small.png,,,x,,\n"
                                    "small.png,,,,nomask.png,\n"
                                    "small.png,,,,,curly\n"
                                    "small.png,,,,,\n")
    settled, tasks = plan(read_manifest(tmp_path / "m.csv"), tmp_path / "out", BatchOptions())
    errors = [r["error"] for r in settled]
    assert all(r["status"] == "failed" for r in settled) and len(errors) == 7, errors
    for error, needle in zip(errors, ("missing.png: no such drawing", "head_box: expected four", "outside the 64x48",
                                      "mode colour: expected color or lines", "seed 'x'", "hair_mask",
                                      "template curly")):
        assert needle in error, (needle, error)
    assert [t.job.row for t in tasks] == [9]


# ----------------------------------------------------------------------------- batches


def _manifest(folder: Path, drawing) -> Path:
    """Twelve rows: three fits of ``drawing`` (bob at half size: tests/scenes.py ``half_bob``;
    one of them in a subfolder, one from its hair mask) and nine drawings or rows broken on
    purpose."""
    bob = drawing.path.read_bytes()
    box = drawing.box_arg
    (folder / "sub").mkdir(parents=True)
    (folder / "bob.png").write_bytes(bob)
    (folder / "sub" / "bob.png").write_bytes(bob)
    (folder / "bob.hair.png").write_bytes(drawing.hair.read_bytes())
    (folder / "corrupt.png").write_bytes(bob[: len(bob) // 3])  # truncated
    (folder / "notes.png").write_text("not an image")
    Image.new("RGB", (256, 256), "white").save(folder / "blank.png")
    Image.new("L", (100, 100), 255).save(folder / "wrong_size.hair.png")
    # The drawings that fail in a worker come first, so a batch stopped after its tenth settled
    # row (the four of them, the five refused before any worker, one fit) stops fits under way.
    rows = [("corrupt.png", "", "", "", "", ""), ("notes.png", "", "", "", "", ""), ("blank.png", "", "", "", "", ""),
            ("bob.png", box, "", "", "wrong_size.hair.png", ""),
            ("bob.png", box, "", "", "", ""), ("sub/bob.png", box, "", "", "", ""),
            ("bob.png", box, "", "", "bob.hair.png", ""),
            ("missing.png", "", "", "", "", ""), ("bob.png", "1,2,3", "", "", "", ""),
            ("bob.png", box, "colour", "", "", ""), ("bob.png", "", "", "-1", "", ""),
            ("bob.png", box, "", "", "", "curly")]
    with open(folder / "m.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["path", "head_box", "mode", "seed", "hair_mask", "template"])
        w.writerows(rows)
    return folder / "m.csv"


def _batch(manifest: Path, out: Path, *extra: str, stop_after: int | None = None):
    """Run the CLI; with ``stop_after``, SIGTERM it once that many drawings are settled. Returns
    the exit code, what it printed, and the processes it left (found by a mark in their
    environment, which every worker and Ray process it started inherits)."""
    mark = uuid.uuid4().hex
    env = dict(os.environ, DIFFHAIR_TEST_BATCH=mark)
    proc = subprocess.Popen([sys.executable, "-m", "diffhair.cli", "fit-batch", str(manifest), "--out", str(out),
                             *SMALL, *extra], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    said = []
    with proc.stdout:
        for line in proc.stdout:
            said.append(line)
            if stop_after is not None and line.startswith(f"[{stop_after}/"):
                # The next fits under way (one of bob at half size and 64 px took 20 s here, beside
                # other jobs).
                time.sleep(2)
                proc.send_signal(signal.SIGTERM)
    code = proc.wait(timeout=900)
    return code, "".join(said), _marked(mark)


def _marked(mark: str) -> list[str]:
    left = []
    for env in Path("/proc").glob("[0-9]*/environ"):
        try:
            if f"DIFFHAIR_TEST_BATCH={mark}".encode() in env.read_bytes().split(b"\0"):
                left.append(env.parent.name)
        except OSError:
            pass
    return left


def _summary(out: Path) -> list[dict]:
    with open(out / "summary.csv", newline="") as f:
        return [{k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in csv.DictReader(f)]


@pytest.mark.slow
def test_a_batch_is_the_same_on_local_workers_on_ray_and_interrupted_and_resumed(tmp_path, half_bob):
    if importlib.util.find_spec("ray") is None:
        missing("Ray is not installed (pip install 'diffhair[ray]')")
    manifest = _manifest(tmp_path / "in", half_bob)

    code, said, left = _batch(manifest, tmp_path / "local", "--workers", "2")
    assert code == 1, said  # some drawings failed
    assert not left, f"processes left running: {left}"
    rows = _summary(tmp_path / "local")
    fits = rows[4:7]
    assert [r["status"] for r in rows] == ["failed"] * 4 + ["done"] * 3 + ["failed"] * 5, said
    assert [r["folder"] for r in fits] == ["bob-2", "bob-3", "bob-4"]  # after the bad mask's row, "bob"
    for r, needle in zip(rows[:4] + rows[7:], ("corrupt.png", "notes.png", "no hair found", "the mask is 100x100",
                                               "no such drawing", "head_box", "mode colour", "seed -1",
                                               "template curly")):
        assert needle in r["error"], (needle, r)
    assert all(float(r["hair_iou"]) > 0.6 for r in fits), rows
    assert fits[0]["hair_iou"] == fits[1]["hair_iou"] != fits[2]["hair_iou"]  # the same drawing; another mask
    report = json.loads((tmp_path / "local" / "bob-2" / "report.json").read_text())
    assert report["steps"] == 12 and report["peak_memory_mb"] > 100 and 0 < report["compile_s"] < report["seconds"]
    assert {"summary.png", "index.html"} <= {p.name for p in (tmp_path / "local").iterdir()}
    page = (tmp_path / "local" / "index.html").read_text()
    assert page.index("missing.png") < page.index("sub/bob.png")  # worst first: the failures lead

    # Run again: nothing left to fit but the failures, tried again.
    code, said, left = _batch(manifest, tmp_path / "local", "--workers", "2")
    assert code == 1 and not left and _summary(tmp_path / "local") == rows
    assert "hair IoU" in said and said.count("failed:") == 9

    # Stopped once the nine broken rows and one fit are settled: the other fits are under way.
    code, said, left = _batch(manifest, tmp_path / "cut", "--workers", "2", stop_after=10)
    assert code == 130 and not left, (said, left)
    cut = _summary(tmp_path / "cut")
    assert sum(r["status"] == "done" for r in cut) < 3 and {"interrupted", "pending"} & {r["status"] for r in cut}
    # Finished on Ray (one batch run fewer than fitting it there from scratch as well): its actors
    # resume the interrupted fits and fit the pending ones to what the local workers gave.
    code, said, left = _batch(manifest, tmp_path / "cut", "--workers", "2", "--ray", "auto")
    assert code == 1 and not left, (said, left)
    assert _summary(tmp_path / "cut") == rows, said


@pytest.mark.slow
def test_a_ray_worker_that_does_not_see_the_output_folder_is_sent_the_drawing_and_sends_back_the_fit(tmp_path,
                                                                                                   half_bob):
    """A cluster without a shared file system: the worker's scratch folder is written back here,
    the same fit that fitting in place gives."""
    from diffhair.fit.batch import run_task
    from diffhair.fit.ray_workers import FitActor, _inputs, _write_back

    manifest = tmp_path / "m.csv"
    (tmp_path / "bob.png").write_bytes(half_bob.path.read_bytes())
    (tmp_path / "bob.hair.png").write_bytes(half_bob.hair.read_bytes())
    manifest.write_text(f'path,head_box,hair_mask\nbob.png,"{half_bob.box_arg}",bob.hair.png\n')
    options = BatchOptions(template="bob", steps=12, size=64)
    (task,) = plan(read_manifest(manifest), tmp_path / "here", options)[1]
    actor = FitActor(None, str(tmp_path / "no-token"), "token")
    assert not actor.sees_output()
    row, files = actor.fit(task, _inputs(task))
    assert row["status"] == "done" and row["path"] == str(tmp_path / "bob.png"), row
    assert {"report.json", "style.json", "checkpoint.npz", "hair_mask.png"} <= set(files)
    _write_back(Path(task.folder), files)
    direct = run_task(plan(read_manifest(manifest), tmp_path / "direct", options)[1][0])
    assert direct["hair_iou"] == row["hair_iou"]
    assert (tmp_path / "here" / "bob" / "style.json").read_bytes() == (tmp_path / "direct" / "bob" / "style.json").read_bytes()
    # Back here it is a finished fit: a batch run again finds it done.
    settled, tasks = plan(read_manifest(manifest), tmp_path / "here", options)
    assert not tasks and settled[0]["status"] == "done"


def test_a_missing_ray_is_one_line_and_exit_2(tmp_path, capsys, monkeypatch):
    (tmp_path / "m.csv").write_text(f'path,head_box\n{DRAWINGS / "bob.png"},"{BOB_BOX}"\n')
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray raises ImportError
    assert main(["fit-batch", str(tmp_path / "m.csv"), "--out", str(tmp_path / "out"), "--ray", "auto"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "pip install 'diffhair[ray]'" in err[0], err


def test_bad_rows_alone_are_a_batch_that_ends_without_workers(tmp_path, capsys):
    (tmp_path / "m.csv").write_text("path\nmissing.png\n")
    assert main(["fit-batch", str(tmp_path / "m.csv"), "--out", str(tmp_path / "out")]) == 1
    with open(tmp_path / "out" / "summary.csv", newline="") as f:
        (row,) = csv.DictReader(f)
    assert row["status"] == "failed" and "no such drawing" in row["error"]
    assert "fitted 0 of 1 drawings" in capsys.readouterr().out
