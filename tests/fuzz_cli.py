"""A fuzz campaign of the command line (issue 16): hypothesis draws commands, arguments and input
files, good and bad, and stops some runs with SIGINT or SIGTERM (once or twice) at a random
moment of whatever phase they are in. Every run must exit 0, 2 or 130, print no traceback, say
what went wrong in one line when it exits 2, and leave its output folder holding one fit's
complete outputs, or a checkpoint and its style, or nothing: never a mix, never a temporary file.

    python -m tests.fuzz_cli --runs 200 --seed 0 --json fuzz.json

It is a campaign, not a test (a run takes seconds to a minute, 200 take about an hour on two
cores): its counts are recorded in docs/limits.md. Runs use their own compile cache, so later
fits start fast, as users' do.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import seed as hypothesis_seed
from hypothesis import strategies as st

ROOT = Path(__file__).resolve().parents[1]
DRAWINGS = ROOT / "docs" / "drawings"
BOX = "151,145,361,355"
sys.path.insert(0, str(ROOT))  # for tests.test_properties
from diffhair.fit.report import FINAL_OUTPUTS  # noqa: E402

CHECKPOINT = "checkpoint.npz"


def make_files(folder: Path) -> dict[str, Path]:
    """The inputs runs draw from: good files and damaged ones."""
    from PIL import Image

    from diffhair.style import save_style
    from diffhair.templates import template
    from tests.test_properties import MINIMAL

    f = {}
    f["bob.png"], f["lines.png"] = DRAWINGS / "bob.png", DRAWINGS / "bob.lines.png"
    f["swept.jpg"] = DRAWINGS / "swept.jpg"
    data = (DRAWINGS / "bob.png").read_bytes()
    for name, content in {"truncated.png": data[: len(data) // 3], "random.png": random.Random(0).randbytes(4000),
                          "empty.png": b"", "text.png": b"not an image\n"}.items():
        (folder / name).write_bytes(content)
        f[name] = folder / name
    Image.new("RGB", (64, 64), "white").save(folder / "white.png")
    Image.new("RGB", (4, 4), "black").save(folder / "tiny.png")
    f["white.png"], f["tiny.png"] = folder / "white.png", folder / "tiny.png"
    for name in ("bob", "long", "spiky"):
        save_style(template(name), folder / f"{name}.json")
        f[f"{name}.json"] = folder / f"{name}.json"
    (folder / "minimal.json").write_bytes(MINIMAL)
    f["minimal.json"] = folder / "minimal.json"
    for i in range(3):
        b = bytearray(MINIMAL)
        rng = random.Random(i)
        for _ in range(2):
            b[rng.randrange(len(b))] = rng.choice(b'0123456789.-e,[]{}": ')
        (folder / f"edited{i}.json").write_bytes(bytes(b))
        f[f"edited{i}.json"] = folder / f"edited{i}.json"
    (folder / "nan.json").write_text((folder / "bob.json").read_text().replace("0.35", "NaN", 1))
    f["nan.json"] = folder / "nan.json"
    return f


# Each argument is drawn from values a user would give and from bad ones. Most runs use only the
# good ones (else nearly every run stops at its first bad argument, and few fits would be stopped
# mid-way); the rest mix both.
GOOD_STYLES, BAD_STYLES = ["bob.json", "long.json", "spiky.json", "minimal.json"], [
    "edited0.json", "edited1.json", "edited2.json", "nan.json", "missing.json", "bob.png"]
GOOD_DRAWINGS, BAD_DRAWINGS = ["bob.png", "bob.png", "lines.png", "swept.jpg"], [
    "truncated.png", "random.png", "empty.png", "text.png", "white.png", "tiny.png", "missing.png", "bob.json"]
GOOD_ANGLES, BAD_ANGLES = ["0", "30", "-45", "180", "85"], ["nan", "inf", "-inf", "1e9", "x", "90"]
GOOD_BOXES, BAD_BOXES = [BOX, "140,150,350,360"], ["1,2,3", "400,400,900,900", "0,0,0,0", "nan,1,2,3"]


@st.composite
def commands(draw) -> dict:
    """One command line, and what to do to it while it runs."""
    good = draw(st.integers(0, 9)) < 7

    def pick(ok: list, bad: list):
        return draw(st.sampled_from(ok if good else ok + bad + bad))

    kind = draw(st.sampled_from(["fit"] * 6 + ["render"] * 2 + ["export", "animate", "segment", "demo", "templates"]))
    args: list[str] = [kind]
    prefill = None
    if kind in ("fit", "demo"):
        if kind == "fit":
            drawing = pick(GOOD_DRAWINGS, BAD_DRAWINGS)
            args += ["{" + drawing + "}"]
            if drawing.startswith("bob") and draw(st.integers(0, 3)) > 0:
                args += ["--head-box", pick(GOOD_BOXES, BAD_BOXES)]
            if draw(st.integers(0, 3)) == 0 or drawing == "lines.png":
                args += ["--mode", pick(["lines"] if drawing == "lines.png" else ["color", "lines"], ["paint"])]
            if draw(st.integers(0, 2)) == 0:
                args += ["--template", pick(["bob", "long", "spiky", "auto"], ["afro"])]
            elif draw(st.integers(0, 4)) == 0:
                args += ["--init", "{" + pick(GOOD_STYLES, BAD_STYLES) + "}"]
            if draw(st.integers(0, 4)) == 0:
                args += ["--seed", pick(["0", "7", str(2**32 - 1)], ["-1", str(2**32), "x"])]
        args += ["--out", "{out}", "--steps", pick(["2", "4", "6", "30"], ["0", "-1", "x"]),
                 "--size", pick(["64", "64", "96"], ["8", "4096", "x"])]
        if draw(st.integers(0, 2)) == 0:
            args += ["--resume"]
        prefill = draw(st.sampled_from([None, None, "finished", "interrupted", "junk"]))
    elif kind == "render":
        args += ["{" + pick(GOOD_STYLES, BAD_STYLES) + "}", "--out", "{out}/r.png", "--size",
                 pick(["64", "96", "48,40", "16"], ["0", "-5", "100000", "nan", "abc"])]
        for opt, ok, bad in (("--yaw", GOOD_ANGLES, BAD_ANGLES), ("--pitch", GOOD_ANGLES, BAD_ANGLES),
                             ("--head-box", ["10,10,50,50"], BAD_BOXES),
                             ("--layer", ["composite", "hair", "depth", "diffuse", "outline"], ["bogus"]),
                             ("--backend", ["gl", "jax"], ["cuda"])):
            if draw(st.booleans()):
                args += [opt, pick(ok, bad)]
    elif kind == "export":
        args += ["{" + pick(GOOD_STYLES, BAD_STYLES) + "}", "--out",
                 pick(["{out}/h.glb"], ["{out}/h.obj", "{out}/no/h.glb"])]
    elif kind == "animate":
        args += ["{" + pick(GOOD_STYLES, BAD_STYLES) + "}", "--out", pick(["{out}/a.gif", "{out}/a.mp4"], ["{out}/a.txt"]),
                 "--frames", pick(["4", "8"], ["0", "-2", "100000", "x"]), "--size", pick(["48", "64"], ["0", "20000"]),
                 "--motion", pick(["sway", "nod", "turn", "wind"], ["spin"])]
    elif kind == "segment":
        drawing = pick(GOOD_DRAWINGS, BAD_DRAWINGS)
        args += ["{" + drawing + "}", "--out", "{out}/mask.png"]
        if drawing.startswith("bob") and draw(st.booleans()):
            args += ["--head-box", pick(GOOD_BOXES, BAD_BOXES)]
        if drawing == "lines.png":
            args += ["--mode", "lines"]
    else:
        args += pick([[], ["--export", "bob", "{out}/t.json"]], [["--export", "afro", "{out}/t.json"],
                                                                 ["--export", "bob", "{out}/no/t.json"]])
    stop = None
    if kind in ("fit", "demo", "animate", "render", "segment") and draw(st.integers(0, 3)) > 0:
        # Fits at these sizes take 10 to 60 s here: a stop anywhere from loading to writing.
        stop = {"after_s": draw(st.floats(0.2, 50.0)), "signal": draw(st.sampled_from(["SIGINT", "SIGTERM"])),
                "twice": draw(st.booleans())}
    return {"args": args, "stop": stop, "prefill": prefill, "good": good}


def _prefill(out: Path, how: str | None, finished: Path, interrupted: Path) -> None:
    if how == "finished":
        shutil.copytree(finished, out, dirs_exist_ok=True)
    elif how == "interrupted":
        shutil.copytree(interrupted, out, dirs_exist_ok=True)
    elif how == "junk":
        out.mkdir(parents=True, exist_ok=True)
        (out / CHECKPOINT).write_bytes(b"PK\x03\x04 junk")
        (out / "style.json").write_text("{}")


def folder_state(out: Path) -> str:
    """``complete``, ``checkpoint``, ``empty`` or what is wrong with the folder."""
    if not out.exists():
        return "empty"
    names = {p.name for p in out.iterdir()}
    if any(n.endswith(".tmp") for n in names):
        return "temporary file left: " + ", ".join(sorted(n for n in names if n.endswith(".tmp")))
    fit_names = names & (set(FINAL_OUTPUTS) | {CHECKPOINT, "style.json"})
    if not fit_names:
        return "empty"
    if "report.json" in names:
        missing = [n for n in FINAL_OUTPUTS if n not in names]
        return "complete" if not missing and "style.json" in names else f"report without {', '.join(missing)}"
    if fit_names <= {CHECKPOINT, "style.json"}:
        return "checkpoint" if "style.json" in fit_names else "checkpoint without style"
    return "mixed: " + ", ".join(sorted(fit_names))


def run_one(cmd: dict, files: dict, work: Path, env: dict, finished: Path, interrupted: Path) -> dict:
    out = Path(tempfile.mkdtemp(dir=work))
    shutil.rmtree(out)
    if cmd["prefill"]:
        _prefill(out, cmd["prefill"], finished, interrupted)
    elif cmd["args"][0] in ("render", "export", "animate", "segment", "templates"):
        out.mkdir()
    before = folder_state(out)
    names = {**{k: str(v) for k, v in files.items()}, "missing.json": str(work / "missing.json"),
             "missing.png": str(work / "missing.png"), "out": str(out)}
    argv = [re.sub(r"\{([^}]+)\}", lambda m: names[m.group(1)], a) for a in cmd["args"]]
    t0 = time.monotonic()
    proc = subprocess.Popen([sys.executable, "-m", "diffhair.cli", *argv], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)
    stop = cmd["stop"]
    signalled = 0
    if stop:
        try:
            proc.wait(timeout=stop["after_s"])
        except subprocess.TimeoutExpired:
            sig = getattr(signal, stop["signal"])
            proc.send_signal(sig)
            signalled = 1
            if stop["twice"]:
                time.sleep(random.uniform(0.0, 1.0))
                if proc.poll() is None:
                    proc.send_signal(sig)
                    signalled = 2
    try:
        stdout, stderr = proc.communicate(timeout=900)
    except subprocess.TimeoutExpired:
        proc.kill()
        stdout, stderr = proc.communicate()
    seconds = time.monotonic() - t0
    code = proc.returncode
    problems = []
    if code not in (0, 2, 130):
        problems.append(f"exit {code}")
    if "Traceback" in stderr:
        problems.append("traceback")
    err = stderr.strip().splitlines()
    if code == 2 and (len(err) != 1 or not err[0].startswith("diffhair")):
        problems.append(f"exit 2 with {len(err)} lines")
    if code == 130 and not signalled:
        problems.append("130 without a signal")
    state = folder_state(out) if cmd["args"][0] in ("fit", "demo") else "n/a"
    if state not in ("complete", "checkpoint", "empty", "n/a"):
        problems.append(f"folder {state}")
    if cmd["args"][0] in ("fit", "demo") and code == 0 and state != "complete":
        problems.append(f"exit 0 with folder {state}")
    if code == 2 and state not in ("n/a",) and state != before and not (before == "complete" and state == "checkpoint"):
        problems.append(f"exit 2 changed the folder from {before} to {state}")
    shutil.rmtree(out, ignore_errors=True)
    return {"argv": [a.replace(str(work), "WORK").replace(str(ROOT), "ROOT") for a in argv], "good": cmd["good"],
            "stop": stop,
            "signalled": signalled, "prefill": cmd["prefill"], "exit": code, "seconds": round(seconds, 1),
            "folder": state, "problems": problems, "stderr_tail": err[-3:]}


def _reference_folders(work: Path, env: dict) -> tuple[Path, Path]:
    """A finished fit and an interrupted one, to prefill output folders with."""
    finished, interrupted = work / "ref-finished", work / "ref-interrupted"
    base = [sys.executable, "-m", "diffhair.cli", "fit", str(DRAWINGS / "bob.png"), "--head-box", BOX, "--template",
            "bob", "--size", "64"]
    subprocess.run(base + ["--out", str(finished), "--steps", "4"], env=env, check=True, capture_output=True)
    p = subprocess.Popen(base + ["--out", str(interrupted), "--steps", "400"], env=env, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE)
    while not (interrupted / CHECKPOINT).exists() and p.poll() is None:
        time.sleep(0.5)
    time.sleep(2.0)
    p.send_signal(signal.SIGINT)
    p.communicate()
    assert folder_state(finished) == "complete" and folder_state(interrupted) == "checkpoint"
    return finished, interrupted


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", type=Path, help="write every run's record here")
    a = ap.parse_args()
    random.seed(a.seed)
    work = Path(tempfile.mkdtemp(prefix="diffhair-fuzz-"))
    env = {**os.environ, "JAX_PLATFORMS": "cpu", "DIFFHAIR_CACHE": str(work / "xla"), "PYTHONUNBUFFERED": "1"}
    files = make_files(work)
    finished, interrupted = _reference_folders(work, env)
    records: list[dict] = []

    @settings(max_examples=a.runs, database=None, deadline=None, phases=[Phase.generate],
              suppress_health_check=list(HealthCheck))
    @given(commands())
    def campaign(cmd):
        rec = run_one(cmd, files, work, env, finished, interrupted)
        records.append(rec)
        mark = "ok" if not rec["problems"] else "PROBLEM " + "; ".join(rec["problems"])
        print(f"{len(records):4d} exit {rec['exit']:3d} {rec['seconds']:6.1f} s {rec['folder']:10s} "
              f"{' '.join(rec['argv'])[:110]} {'(stopped)' if rec['signalled'] else ''} {mark}", flush=True)

    hypothesis_seed(a.seed)(campaign)()
    shutil.rmtree(work, ignore_errors=True)
    bad = [r for r in records if r["problems"]]
    exits = Counter(r["exit"] for r in records)
    kinds = Counter(r["argv"][0] for r in records)
    summary = {"runs": len(records), "with_problems": len(bad), "exits": dict(exits), "commands": dict(kinds),
               "stopped": sum(r["signalled"] > 0 for r in records),
               "stopped_twice": sum(r["signalled"] == 2 for r in records),
               # where the stopped fits were: nothing written yet, in their steps, or done/writing
               "stopped_fits_left": dict(Counter(r["folder"] for r in records if r["signalled"] and r["folder"] != "n/a")),
               "good_runs": sum(r["good"] for r in records),
               "folders": dict(Counter(r["folder"] for r in records if r["folder"] != "n/a")),
               "seconds": round(sum(r["seconds"] for r in records), 1)}
    print(json.dumps(summary))
    if a.json:
        a.json.write_text(json.dumps({"summary": summary, "runs": records}, indent=1))
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
