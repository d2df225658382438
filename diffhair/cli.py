"""The ``diffhair`` command line. Bad input gets one line on stderr and exit code 2."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from .errors import DiffhairError

LAYERS = ("composite", "hair", "outline", "highlight", "diffuse", "depth")
DEPTH_FARTHEST = 32 / 255  # the gray of the farthest hair in a depth PNG (no hair: 0)
MOTIONS = ("sway", "nod", "turn", "wind")  # diffhair.physics.MOTIONS (not imported: keeps --help fast)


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


def _angle(limit: float):
    """An argparse type: a finite number of degrees within +-``limit``."""
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected degrees, got {text!r}") from None
        if not -limit <= value <= limit:  # NaN fails this too
            raise argparse.ArgumentTypeError(f"expected finite degrees from {-limit:g} to {limit:g}, got {text!r}")
        return value

    return parse


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="diffhair", description="Fit and render stylized cartoon hair (Shin, Haller, Mukundan 2006).")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    t = sub.add_parser("templates", help="list the built-in hairstyles, or export one as a style file")
    t.add_argument("--export", nargs=2, metavar=("NAME", "FILE.json"), help="write template NAME to FILE.json")

    r = sub.add_parser("render", help="render a style file to PNG")
    r.add_argument("style", metavar="STYLE.json")
    r.add_argument("--out", required=True, metavar="FILE.png")
    r.add_argument("--size", type=_size, default=(512, 512), metavar="W[,H]")
    r.add_argument("--backend", choices=("gl", "jax"), default="gl",
                   help="gl: the real-time OpenGL pipeline (default); jax: the differentiable renderer at hard settings")
    r.add_argument("--layer", choices=LAYERS, default="composite")
    r.add_argument("--head-box", metavar="X0,Y0,X1,Y1", help="pixel box of the head sphere's outline")
    r.add_argument("--yaw", type=_angle(360), default=0.0, help="camera yaw in degrees (default 0: front)")
    r.add_argument("--pitch", type=_angle(85), default=0.0, help="camera pitch in degrees, -85 to 85")

    a = sub.add_parser("animate", help="animate a style with spring-mass physics, write GIF or MP4")
    a.add_argument("style", metavar="STYLE.json")
    a.add_argument("--out", required=True, metavar="FILE.gif|.mp4")
    a.add_argument("--frames", type=int, default=48, help="frames of one loop (default 48, at 24 frames/s)")
    a.add_argument("--motion", choices=MOTIONS, default="sway", help="head motion or wind (default sway)")
    a.add_argument("--size", type=_size, default=(384, 384), metavar="W[,H]")

    v = sub.add_parser("view", help="interactive window (orbit, light, toggles for each pass), or with --web a "
                                    "page for a browser (three.js, three-vrm: MToon and spring bones)")
    v.add_argument("style", metavar="STYLE.json")
    v.add_argument("--size", type=_size, default=(768, 768), metavar="W[,H]")
    v.add_argument("--web", action="store_true", help="serve a web page on 127.0.0.1 instead of opening a window")
    v.add_argument("--port", type=int, default=8765, help="the web page's port (with --web; default 8765, 0: any free)")
    v.add_argument("--frames", type=int, help="close after this many frames (default: when the window closes)")
    v.add_argument("--screenshot", metavar="FILE.png", help="save the last frame (with --frames)")

    e = sub.add_parser("export", help="export a style: skinned hair with spring bones as glTF 2.0 (.glb) or a "
                                      "VRM avatar (.vrm), or the strands as USD curves (.usda, .usdc)")
    e.add_argument("style", metavar="STYLE.json")
    e.add_argument("--out", required=True, metavar="FILE.glb|FILE.vrm|FILE.usda|FILE.usdc",
                   help="the format follows the name: .glb (glTF 2.0 binary: the hair on chains of joints with "
                        "VRMC_springBone and MToon), .vrm (the same on a minimal humanoid), .usda / .usdc / .usd "
                        "(USD curves, needs pip install 'diffhair[usd]')")
    e.add_argument("--vrm", type=int, choices=(0, 1), help="VRM version of a .vrm file (default 1)")
    e.add_argument("--max-bones", type=int, metavar="N",
                   help="at most N joints for the hair (.glb, .vrm): neighbouring strands share chains "
                        "(default: one chain a strand, a joint at each control point)")

    f = sub.add_parser("fit", help="fit a hairstyle to a drawing")
    f.add_argument("drawing", metavar="DRAWING", help=DRAWING_HELP)
    _fit_arguments(f)
    _drawing_arguments(f)
    f.add_argument("--hair-mask", metavar="MASK.png",
                   help="your own hair mask (8-bit grey, the drawing's size, white = hair) instead of the "
                        "automatic one; the colours still come from the drawing")
    f.add_argument("--head", choices=("face", "cranium"), default="face",
                   help="face: the head sphere's outline is the face box (default); cranium: an anime skull "
                        "sitting on the chin, sized by the hair round it and turned by the face's tilt")
    f.add_argument("--body", choices=("none", "auto", "bust"), default="none",
                   help="none: the head alone (default); bust: a neck and shoulders under the chin, which hide the "
                        "hair that hangs behind them (drawn cut off by the clothes); auto: the bust where the "
                        "drawing shows a body under the chin")
    f.add_argument("--template", default="auto", help="initial template, or auto to try each (default)")
    f.add_argument("--init", metavar="STYLE.json", help="start from this style file instead of a template")

    fb = sub.add_parser("fit-batch", help="fit every drawing of a manifest (CSV, JSON Lines) or a folder")
    fb.add_argument("manifest", metavar="MANIFEST",
                    help="a .csv (header row) or .jsonl file, a drawing a row: path (relative to the manifest's "
                         "folder) and optionally head_box, mode, hair_mask, template, seed; or a folder of drawings")
    fb.add_argument("--out", required=True, metavar="DIR", help="output folder: DIR/NAME/ per drawing, as fit "
                    "writes, and DIR/summary.csv, summary.png, index.html")
    fb.add_argument("--workers", type=int, default=1, help="fits at once (default 1): local processes, or Ray actors")
    fb.add_argument("--ray", metavar="auto|ADDRESS",
                    help="run on Ray: auto starts a local runtime, ADDRESS joins a cluster (pip install 'diffhair[ray]')")
    fb.add_argument("--gpus-per-worker", type=float, default=0.0, metavar="G",
                    help="with --ray: the GPUs each worker asks Ray for (default 0: fit on the CPU)")
    fb.add_argument("--mode", choices=("color", "lines"), default="color", help="default for rows without a mode")
    fb.add_argument("--template", default="auto", help="default for rows without a template (default auto)")
    fb.add_argument("--head", choices=("face", "cranium"), default="face", help="every fit's head (see fit --head)")
    fb.add_argument("--body", choices=("none", "auto", "bust"), default="none", help="every fit's body (see fit --body)")
    fb.add_argument("--steps", type=int, default=150, help="Adam steps a fit (default 150)")
    fb.add_argument("--size", type=int, default=256, help="working resolution, longer side (default 256)")
    fb.add_argument("--seed", type=int, default=0, help="default for rows without a seed")

    g = sub.add_parser("segment", help="find the hair in a drawing: write the mask a fit starts from")
    g.add_argument("drawing", metavar="DRAWING", help=DRAWING_HELP)
    g.add_argument("--out", required=True, metavar="MASK.png", help="the hair mask (8-bit grey, white = hair)")
    g.add_argument("--sheet", metavar="SHEET.png", help="also an overlay sheet to check the mask at a glance")
    _drawing_arguments(g)

    ev = sub.add_parser("eval", help="the generated-drawing benchmark: fit drawings with known hair, score them")
    ev.add_argument("--generated", type=int, required=True, metavar="N", help="how many drawings")
    ev.add_argument("--seed", type=int, default=4000,
                    help="first drawing's seed (default 4000; below 1000 are for tuning, and docs/fitting.md "
                         "lists the held-out ranges already reported)")
    ev.add_argument("--out", default="diffhair-eval", metavar="DIR", help="output folder (default diffhair-eval)")
    ev.add_argument("--mode", choices=("color", "lines", "flat"), default="color",
                    help="cel drawings, line art, or flat: plain cel drawings of the docs/drawings kind "
                         "(the head alone on paper, outlined, fitted as colour)")
    ev.add_argument("--given", choices=("truth", "auto"), default="truth",
                    help="truth: each fit is given the true hair mask and face box (the fitting alone, default); "
                         "auto: both found in the drawing (the whole product)")
    ev.add_argument("--head", choices=("face", "cranium"), default="face", help="the fits' head (see fit --head)")
    ev.add_argument("--body", choices=("none", "auto", "bust"), default="none", help="the fits' body (see fit --body)")
    ev.add_argument("--template", default="auto", help="every fit's initial template, or auto (default)")
    ev.add_argument("--steps", type=int, default=150, help="Adam steps a fit (default 150)")
    ev.add_argument("--size", type=int, default=256, help="working resolution (default 256)")
    ev.add_argument("--no-grow", dest="grow", action="store_false", help="the fits without growth (see fit --no-grow)")

    d = sub.add_parser("demo", help="fit the bundled example drawing")
    _fit_arguments(d, out_default="diffhair-demo")

    b = sub.add_parser("bench", help="measure the renderer on this machine")
    b.add_argument("--json", action="store_true", help="print one JSON object")
    b.add_argument("--only", choices=("jax", "gl", "demo"), help="run only this part")
    b.add_argument("--repeats", type=int, default=7, help="timed runs per figure (median)")
    return p


DRAWING_HELP = ("PNG, JPEG or WebP (a cel drawing or line art), or a layered PSD or OpenRaster (.ora) file "
                "whose hair is on layers named for it")


def _drawing_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--mode", choices=("color", "lines"), default="color",
                   help="color: a cel drawing (tones, highlight, lines); lines: line art only")
    p.add_argument("--head-box", metavar="X0,Y0,X1,Y1",
                   help="pixel box of the face: cheek to cheek, its bottom at the chin (anime faces are small "
                        "under the hair: the face, not the skull). Default: found in the drawing (its eyes), "
                        "else centred, 40%% of the shorter side, its centre at 45%% of the height")
    p.add_argument("--hair-layer", action="append", metavar="NAME",
                   help="with a PSD/ORA file: a layer or group that is hair (repeat for more); default: the "
                        "layers named for hair (hair, bangs, 髪, 前髪, 後ろ髪, ...)")


def _fit_arguments(p: argparse.ArgumentParser, out_default: str | None = None) -> None:
    p.add_argument("--out", required=out_default is None, default=out_default, metavar="DIR",
                   help="output folder" + (f" (default {out_default})" if out_default else ""))
    p.add_argument("--steps", type=int, default=150, help="Adam steps (default 150)")
    p.add_argument("--size", type=int, default=256, help="working resolution, longer side (default 256)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--resume", action="store_true", help="continue from DIR/checkpoint.npz")
    p.add_argument("--no-grow", dest="grow", action="store_false",
                   help="keep every strand near its template: do not lay hidden strands along drawn hair that "
                        "nothing covers (twin tails, spikes, locks no template has)")


def main(argv: list[str] | None = None) -> int:
    """The command line; ``argv`` None: this process's own (then a stopped run exits at once)."""
    from .stop import stop_on_signals

    # SIGTERM stops like Ctrl-C, so a fit can write its checkpoint. First of all: a stop while
    # the heavy modules load is a stop too, not a traceback.
    with stop_on_signals(final=argv is None):
        try:
            args = _parser().parse_args(argv)
        except KeyboardInterrupt:
            print("diffhair: interrupted", file=sys.stderr)
            code = 130
        else:
            code = _run(args)
    if code == 130 and argv is None:
        # A stop may abandon an XLA compile on JAX's threads; the interpreter's teardown under
        # them crashed (exit 139). Everything is written by now: leave without the teardown.
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(130)
    return code


def _run(args) -> int:
    from . import stop

    try:
        import jax  # noqa: F401  (the slowest imports, first: a stop meanwhile waits for them, diffhair.stop)
        import numpy  # noqa: F401

        stop.check()
        if args.command in ("fit", "fit-batch", "demo", "eval", "render", "animate", "view", "bench"):
            from .runtime import keep_freed_memory, use_compile_cache, use_fast_compiling_cpu_kernels

            keep_freed_memory()
            use_fast_compiling_cpu_kernels()
            if args.command != "bench":  # the bench measures compiles
                use_compile_cache()
        return {"templates": _templates, "render": _render, "bench": _bench, "fit": _fit, "demo": _demo,
                "animate": _animate, "view": _view, "export": _export, "segment": _segment,
                "eval": _eval, "fit-batch": _fit_batch}[args.command](args)
    except DiffhairError as e:
        print(f"diffhair: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("diffhair: interrupted", file=sys.stderr)
        return 130
    except MemoryError:  # past what docs/limits.md measured: still one line, not a traceback
        print(f"diffhair: error: out of memory running {args.command} (see docs/limits.md)", file=sys.stderr)
        return 2
    except Exception as e:
        if not _xla_out_of_memory(e):
            raise
        said = str(e).splitlines()[0] if str(e) else "RESOURCE_EXHAUSTED"
        print(f"diffhair: error: out of memory running {args.command}: {said[:160]} (see docs/limits.md)",
              file=sys.stderr)
        return 2


def _xla_out_of_memory(e: BaseException) -> bool:
    """XLA's allocation failures are runtime errors whose status says RESOURCE_EXHAUSTED (a host
    or device buffer it could not allocate), not Python's MemoryError."""
    return type(e).__name__ in ("JaxRuntimeError", "XlaRuntimeError") and "RESOURCE_EXHAUSTED" in str(e)


def _fit(args, drawing=None, head_box=None) -> int:
    from .camera import parse_head_box
    from .fit import FitInterrupted, FitOptions, fit
    from .fit.source import source_size
    from .style import load_style

    drawing = Path(drawing or args.drawing)
    init = load_style(args.init) if getattr(args, "init", None) else None
    if head_box is None and getattr(args, "head_box", None):
        head_box = parse_head_box(args.head_box, *source_size(drawing))
    options = FitOptions(mode=getattr(args, "mode", "color"), head_box=head_box,
                         template=getattr(args, "template", "auto"), init=init, steps=args.steps, size=args.size,
                         seed=args.seed, hair_mask=getattr(args, "hair_mask", None),
                         hair_layers=tuple(getattr(args, "hair_layer", None) or ()), head=getattr(args, "head", "face"),
                         body=getattr(args, "body", "none"), grow=args.grow)
    try:
        fit(drawing, args.out, options, resume=args.resume)
    except FitInterrupted as e:
        print(f"diffhair: {e}", file=sys.stderr)
        return 130
    return 0


def _fit_batch(args) -> int:
    from .fit.batch import BatchInterrupted, BatchOptions, run_batch

    options = BatchOptions(mode=args.mode, template=args.template, steps=args.steps, size=args.size, seed=args.seed,
                           head=args.head, body=args.body)
    try:
        rows = run_batch(args.manifest, args.out, options, workers=args.workers, ray=args.ray,
                         gpus_per_worker=args.gpus_per_worker)
    except BatchInterrupted:
        return 130
    return 0 if all(r["status"] == "done" for r in rows) else 1


def _segment(args) -> int:
    from .camera import parse_head_box
    from .fit.report import segment_sheet
    from .fit.source import describe, open_source, save_mask, source_size
    from .io import check_writable_file, save_png

    out = Path(args.out)
    for name, path in (("--out", out), ("--sheet", Path(args.sheet) if args.sheet else None)):
        if path is None:
            continue
        if path.suffix.lower() != ".png":
            raise DiffhairError(f"{name} {path}: expected a .png file name")
        check_writable_file(path, name)
    size = source_size(args.drawing)
    box = parse_head_box(args.head_box, *size) if args.head_box else None
    src = open_source(args.drawing, args.mode, box, hair_layers=args.hair_layer)
    if not src.hair.any():
        hint = "its hair layers are empty" if src.hair_source.startswith("layers") else \
            "give --head-box, the face's box, if the one used is wrong"
        raise DiffhairError(f"{args.drawing}: no hair found in the drawing ({hint})")
    print(f"head box {','.join(f'{v / src.scale:.0f}' for v in src.head_box)} ({src.box_source})")
    print(describe(src))
    save_mask(out, src.hair, size)
    print(f"wrote {out}")
    if args.sheet:
        save_png(args.sheet, segment_sheet(src.rgb, src.hair, src.head_box))
        print(f"wrote {args.sheet}")
    return 0


def _eval(args) -> int:
    from .fit.evaluate import EvalOptions, run_eval

    run_eval(EvalOptions(count=args.generated, seed=args.seed, kind=args.mode, given=args.given, steps=args.steps,
                         size=args.size, head=args.head, body=args.body, template=args.template,
                         grow=args.grow), Path(args.out))
    return 0


#: The bundled example: docs/drawings/bob.png (MIT), with the head box of its SVG source.
DEMO_HEAD_BOX = (151.0, 145.0, 361.0, 355.0)


def demo_bench() -> dict:
    """``diffhair bench``'s demo figures (the CLI is where the core and diffhair.fit meet)."""
    from .fit.bench import run_demo_bench

    return run_demo_bench()


def _demo(args) -> int:
    from importlib.resources import files

    drawing = files("diffhair") / "data" / "demo.png"
    return _fit(args, drawing=str(drawing), head_box=DEMO_HEAD_BOX)


def _templates(args) -> int:
    from .io import check_writable_file
    from .style import save_style
    from .templates import TEMPLATES, template

    if args.export:
        name, out = args.export
        check_writable_file(out, "--export")
        save_style(template(name), Path(out))
        print(f"wrote {out}")
        return 0
    for name, (make, blurb) in TEMPLATES.items():
        print(f"{name}  {blurb}")
    return 0


def _render(args) -> int:
    import numpy as np

    from .camera import head_camera, parse_head_box
    from .io import check_writable_file, save_png
    from .model import build
    from .render import Renderer, Sharpness
    from .style import load_style

    out = Path(args.out)
    if out.suffix.lower() != ".png":
        raise DiffhairError(f"--out {out}: expected a .png file name")
    check_writable_file(out)
    style = load_style(args.style)
    w, h = args.size
    box = parse_head_box(args.head_box, w, h) if args.head_box else None
    layout, hair, shading = build(style)
    camera = head_camera(w, h, head_center=style.head_center, head_radius=style.head_radius, head_box=box,
                         yaw_deg=args.yaw, pitch_deg=args.pitch)
    if args.backend == "gl":
        from .gl import GLRenderer

        gl = GLRenderer(layout, w, h)
        layers = gl.render(hair, shading, camera)
        gl.release()
    else:
        layers = Renderer(layout, w, h)(hair, shading, camera, Sharpness.hard())
    image = np.asarray(getattr(layers, args.layer))
    if args.layer == "depth":
        d = image
        has = d > 0
        lo, hi = (d[has].min(), d[has].max()) if has.any() else (0.0, 1.0)
        # near 255, the farthest hair 32: still apart from where no hair is (0)
        image = np.where(has, 1.0 - (1.0 - DEPTH_FARTHEST) * (d - lo) / max(hi - lo, 1e-6), 0.0)
    save_png(out, image)
    print(f"wrote {out} ({args.layer}, {w}x{h}, {args.backend})")
    return 0


def _animate(args) -> int:
    from .animate import render_animation
    from .style import load_style

    info = render_animation(load_style(args.style), args.out, frames=args.frames, motion_name=args.motion,
                            size=args.size)
    print(f"wrote {args.out} ({info['frames']} frames, {args.motion}; springs within "
          f"{100 * info['max_stretch']:.2g} % of rest length)")
    return 0


def _export(args) -> int:
    from .export import writer_for
    from .io import check_writable_file
    from .style import load_style

    write = writer_for(args.out, args.vrm, args.max_bones)  # refused before the style is read
    check_writable_file(args.out)
    info = write(load_style(args.style), args.out)
    if "triangles" in info:
        print(f"wrote {args.out} ({info['vertices']} vertices, {info['triangles']} triangles, "
              f"{info['joints']} hair joints)")
    else:
        print(f"wrote {args.out} ({info['strands']} strands as curves, {info['points']} control points)")
    return 0


def _view(args) -> int:
    from .style import load_style
    from .viewer import view

    if args.web:
        if args.frames is not None or args.screenshot:
            raise DiffhairError("--web serves a page: --frames and --screenshot are for the window")
        if not 0 <= args.port <= 65535:
            raise DiffhairError(f"--port {args.port}: expected 0 to 65535")
        from .web import view_web

        return view_web(load_style(args.style), *args.size, args.port)
    if args.frames is not None and args.frames < 1:
        raise DiffhairError(f"--frames: expected at least 1, got {args.frames}")
    if args.screenshot and args.frames is None:
        raise DiffhairError("--screenshot needs --frames N (the frame to save)")
    return view(load_style(args.style), args.size, frames=args.frames, screenshot=args.screenshot)


def _bench(args) -> int:
    import json

    from .bench import format_table, peak_rss_mb, run_bench

    result = run_bench(only=args.only, repeats=max(1, args.repeats))
    if args.only in (None, "gl"):
        from .gl.bench import run_gl_bench

        result.update(run_gl_bench())
    if args.only in (None, "demo"):
        result.update(demo_bench())
        result["peak_rss_mb"] = peak_rss_mb()
    print(json.dumps(result) if args.json else format_table(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
