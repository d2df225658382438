"""The ``diffhair`` command line. Bad input gets one line on stderr and exit code 2."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .errors import DiffhairError

LAYERS = ("composite", "hair", "outline", "highlight", "diffuse", "depth")


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit 2 (argparse prints usage over several)
        self.exit(2, f"{self.prog}: error: {message}\n")


def _size(text: str) -> tuple[int, int]:
    try:
        parts = [int(x) for x in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected W or W,H in pixels, got {text!r}") from None
    if len(parts) == 1:
        parts = parts * 2
    if len(parts) != 2 or not all(16 <= p <= 8192 for p in parts):
        raise argparse.ArgumentTypeError(f"expected W or W,H between 16 and 8192 pixels, got {text!r}")
    return parts[0], parts[1]


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="diffhair", description="Fit and render stylized cartoon hair (Shin, Haller, Mukundan 2006).")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    t = sub.add_parser("templates", help="list the built-in hairstyles, or export one as a style file")
    t.add_argument("--export", nargs=2, metavar=("NAME", "FILE.json"), help="write template NAME to FILE.json")

    r = sub.add_parser("render", help="render a style file to PNG")
    r.add_argument("style", metavar="STYLE.json")
    r.add_argument("--out", required=True, metavar="FILE.png")
    r.add_argument("--size", type=_size, default=(512, 512), metavar="W[,H]")
    r.add_argument("--backend", choices=("jax", "gl"), default="jax")
    r.add_argument("--layer", choices=LAYERS, default="composite")
    r.add_argument("--head-box", metavar="X0,Y0,X1,Y1", help="pixel box of the head sphere's outline")
    r.add_argument("--yaw", type=float, default=0.0, help="camera yaw in degrees (default 0: front)")
    r.add_argument("--pitch", type=float, default=0.0, help="camera pitch in degrees")

    b = sub.add_parser("bench", help="measure the renderer on this machine")
    b.add_argument("--json", action="store_true", help="print one JSON object")
    b.add_argument("--only", choices=("jax",), help="run only this part")
    b.add_argument("--repeats", type=int, default=7, help="timed runs per figure (median)")
    return p


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        return {"templates": _templates, "render": _render, "bench": _bench}[args.command](args)
    except DiffhairError as e:
        print(f"diffhair: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("diffhair: interrupted", file=sys.stderr)
        return 130


def _templates(args) -> int:
    from .style import save_style
    from .templates import TEMPLATES, template

    if args.export:
        name, out = args.export
        save_style(template(name), Path(out))
        print(f"wrote {out}")
        return 0
    for name, (make, blurb) in TEMPLATES.items():
        print(f"{name}  {blurb}")
    return 0


def _render(args) -> int:
    if args.backend == "gl":
        raise DiffhairError("--backend gl: the OpenGL renderer is not in this version yet; use --backend jax")
    import numpy as np

    from .camera import head_camera, parse_head_box
    from .io import save_png
    from .model import build
    from .render import Renderer, Sharpness
    from .style import load_style

    out = Path(args.out)
    if out.suffix.lower() != ".png":
        raise DiffhairError(f"--out {out}: expected a .png file name")
    if not out.parent.exists() and str(out.parent):
        raise DiffhairError(f"--out {out}: folder {out.parent} does not exist")
    style = load_style(args.style)
    w, h = args.size
    box = parse_head_box(args.head_box, w, h) if args.head_box else None
    layout, hair, shading = build(style)
    camera = head_camera(w, h, head_center=style.head_center, head_radius=style.head_radius, head_box=box,
                         yaw_deg=args.yaw, pitch_deg=args.pitch)
    layers = Renderer(layout, w, h)(hair, shading, camera, Sharpness.hard())
    image = np.asarray(getattr(layers, args.layer))
    if args.layer == "depth":
        d = image
        has = d > 0
        lo, hi = (d[has].min(), d[has].max()) if has.any() else (0.0, 1.0)
        image = np.where(has, 1.0 - (d - lo) / max(hi - lo, 1e-6), 0.0)
    save_png(out, image)
    print(f"wrote {out} ({args.layer}, {w}x{h})")
    return 0


def _bench(args) -> int:
    import json

    from .bench import format_table, run_bench

    result = run_bench(only=args.only, repeats=max(1, args.repeats))
    print(json.dumps(result) if args.json else format_table(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
