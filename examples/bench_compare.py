"""Compare ``diffhair bench`` of this tree with another revision's, measured in turn.

    python examples/bench_compare.py b4164e4 --only gl --pairs 5
    python examples/bench_compare.py HEAD~3 --only jax --json > compare.json

The revision is exported from this checkout's git history into a temporary folder (``git
archive``; nothing is built or installed) and both benches run as fresh processes, one after the
other, ``--pairs`` times, the first pair a warm-up that is not counted. This machine's speed
drifts by up to a third over minutes, so the ratios are taken pair by pair (this tree over the
revision) and reported as medians with their range: the form docs/performance.md records.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

import diffhair

#: The figures compared, and whether larger is better.
FIGURES = {"gl_fps": True, "gl_frame_ms": False, "gl_host_ms": False, "jax_compile_s": False,
           "jax_fwd_ms": False, "jax_fwd_bwd_ms": False, "peak_rss_mb": False}
_RUN = "import sys; from diffhair.cli import main; sys.exit(main(sys.argv[1:]))"


def export_revision(checkout: Path, rev: str, into: Path) -> Path:
    """``rev``'s files under ``into`` (the fitter's folder linked where the package expects it)."""
    archive = into / "tree.tar"
    with archive.open("wb") as out:
        subprocess.run(["git", "-C", str(checkout), "archive", rev], stdout=out, check=True)
    tree = into / "tree"
    with tarfile.open(archive) as tar:
        tar.extractall(tree, filter="data")
    if (tree / "fit").is_dir() and not (tree / "diffhair" / "fit").exists():
        (tree / "diffhair" / "fit").symlink_to(Path("..") / "fit")
    return tree


def bench(tree: Path, args: list[str]) -> dict:
    """One ``diffhair bench --json`` of the package at ``tree``, in a fresh process."""
    env = dict(os.environ, PYTHONPATH=str(tree))
    done = subprocess.run([sys.executable, "-c", _RUN, "bench", "--json", *args], env=env, cwd=tempfile.gettempdir(),
                          capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"bench of {tree} failed ({done.returncode}): {done.stderr.strip().splitlines()[-1:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def summary(ours: list[dict], theirs: list[dict]) -> dict:
    """Per figure: both medians and ranges, and the pair-by-pair ratio (this tree / revision)."""
    out = {}
    for key, larger_better in FIGURES.items():
        if key not in ours[0] or key not in theirs[0]:
            continue
        a, b = [r[key] for r in ours], [r[key] for r in theirs]
        ratios = [x / y for x, y in zip(a, b) if y]
        out[key] = {"this": statistics.median(a), "this_range": [min(a), max(a)],
                    "revision": statistics.median(b), "revision_range": [min(b), max(b)],
                    "ratio": statistics.median(ratios), "ratio_range": [min(ratios), max(ratios)],
                    "better": "higher" if larger_better else "lower"}
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("rev", help="the revision to compare with (a commit, tag or branch of this checkout)")
    parser.add_argument("--only", choices=("jax", "gl"), help="run only this part of the bench")
    parser.add_argument("--pairs", type=int, default=4, help="pairs of runs, the first a warm-up (default 4)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args()
    if args.pairs < 2:
        parser.error("--pairs must be at least 2 (the first pair is a warm-up)")
    here = Path(diffhair.__file__).resolve().parent.parent
    if not (here / ".git").exists():
        parser.error(f"{here} is not a git checkout: run this from a clone of diffhair")
    known = subprocess.run(["git", "-C", str(here), "rev-parse", "--verify", "--quiet", f"{args.rev}^{{commit}}"],
                           capture_output=True)
    if known.returncode != 0:
        parser.error(f"{args.rev!r} is not a commit of {here}")
    extra = ["--only", args.only] if args.only else []
    with tempfile.TemporaryDirectory(prefix="diffhair-compare-") as tmp:
        other = export_revision(here, args.rev, Path(tmp))
        ours, theirs = [], []
        for i in range(args.pairs):
            ours.append(bench(here, extra))
            theirs.append(bench(other, extra))
            if not args.json:
                print(f"pair {i + 1}/{args.pairs}" + (" (warm-up)" if i == 0 else ""), file=sys.stderr)
    result = {"revision": args.rev, "tree": str(here), "pairs": args.pairs - 1,
              "figures": summary(ours[1:], theirs[1:])}
    if args.json:
        print(json.dumps(result))
        return
    print(f"this tree ({here}) against {args.rev}, {args.pairs - 1} pairs of runs in turn (medians, ranges):")
    for key, f in result["figures"].items():
        print(f"  {key:<15} {f['this']:>9.2f} ({f['this_range'][0]:.2f} - {f['this_range'][1]:.2f})  "
              f"{f['revision']:>9.2f} ({f['revision_range'][0]:.2f} - {f['revision_range'][1]:.2f})  "
              f"ratio {f['ratio']:.2f} ({f['ratio_range'][0]:.2f} - {f['ratio_range'][1]:.2f}; {f['better']} is better)")


if __name__ == "__main__":
    main()
