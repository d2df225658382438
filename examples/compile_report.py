"""Where the compile time goes: XLA compiles summed by program and by test (or command).

    DIFFHAIR_COMPILE_LOG=/tmp/compiles python -m pytest -q     # or any diffhair command
    python examples/compile_report.py /tmp/compiles [--top 25]

Every process that calls ``diffhair.runtime.use_compile_cache`` (the command line, the test
suite and the processes it starts, batch workers) with DIFFHAIR_COMPILE_LOG set appends its
compiles to that folder (``diffhair.runtime.log_compiles``); reads of the compile cache count
as compiles of a fraction of a second.
"""

from __future__ import annotations

import argparse
import collections
from pathlib import Path

from diffhair.runtime import read_compile_log


def table(rows, key: int, top: int) -> list[str]:
    seconds, count = collections.Counter(), collections.Counter()
    for row in rows:
        seconds[row[key]] += row[2]
        count[row[key]] += 1
    return [f"| {name} | {count[name]} | {s:.1f} |" for name, s in seconds.most_common(top)]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder", type=Path)
    ap.add_argument("--top", type=int, default=20)
    args = ap.parse_args(argv)
    rows = read_compile_log(args.folder)
    if not rows:
        print(f"no compiles logged in {args.folder}")
        return 1
    print(f"{len(rows)} compiles, {sum(r[2] for r in rows):.1f} s\n")
    for title, key in (("program", 1), ("test or command", 0)):
        print(f"| {title} | compiles | s |\n|---|---|---|")
        print("\n".join(table(rows, key, args.top)) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
