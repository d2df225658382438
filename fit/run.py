"""``fit``: a drawing in, a fitted style and its report out (SPEC 3 and 5).

    load + prepare target -> initial styles (a template, every template, or a style file),
    coloured from the drawing's palette and padded to one size -> brief Adam trials, keep the
    best -> Adam coarse to fine -> strand tips the drawing does not show cut back ->
    Levenberg-Marquardt on the shading -> renders, metrics and plots at the drawing's resolution.

Interrupting (Ctrl-C, SIGTERM) writes a checkpoint and the current style; ``resume=True``
continues from the checkpoint. The stages' pieces live in their own modules: the options
(``options``), the starting points and the renderer's plan (``candidate``), the checkpoint
(``checkpoint``), the optimisers (``optimise``, ``refine``), the discrete steps (``grow``,
``trim``) and the outputs (``report``).
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from diffhair import stop
from diffhair.camera import head_camera
from diffhair.io import check_writable_folder
from diffhair.model import to_style
from diffhair.runtime import CompileClock, peak_memory_mb
from diffhair.render.pipeline import Renderer, RenderConfig, Sharpness, _larger, check_memory, overflow
from diffhair.style import Style
from diffhair.templates import TEMPLATES, template

from . import grow, losses, report, trim
from .candidate import Candidate, bucketed, plan_config, standard_sizes
from .checkpoint import CHECKPOINT, check_out, load_checkpoint, restore, restore_initial, save_progress
from .head import fitted_body
from .metrics import score
from .optimise import (TERMS, WEIGHTS, AdamStage, check_gradient_memory, extended, schedule, search_shading,
                       shading_candidates)
from .options import FitOptions
from .refine import choose_shading
from .source import Source, describe, face_tilt, open_source
from .target import ANALYSIS_SIDE, Target, prepare_target

#: ``--template auto``: every template gets TRIAL_STEPS Adam steps, and the best two (the second
#: within TRIAL_CLOSE times the best's loss) go on to TRIAL_FINAL_STEPS before the better is kept.
#: Eight steps favour a template that matches early over one that must move further but can: on
#: the bob line art, spiky led at step 8 (0.045 against bob's 0.057), bob led from step 24 (0.033
#: against 0.036) and fitted it far better (hair IoU 0.954 against 0.861).
TRIAL_STEPS = 8
TRIAL_FINAL_STEPS = 24
TRIAL_CLOSE = 1.5
#: Where in the planned steps growth events come (:func:`grow_steps`).
GROW_AT = (0.35, 0.6)


class FitInterrupted(Exception):
    """The fit was interrupted; a checkpoint and the current style were written to ``out``."""

    def __init__(self, out: Path):
        super().__init__(f"interrupted; checkpoint and current style written to {out} (continue with --resume)")
        self.out = out


@dataclass
class FitResult:
    style: Style
    report: dict
    target: Target
    layers: object  # final Layers at the drawing's resolution

# ----------------------------------------------------------------------------- the fit


def fit(drawing: str | Path, out: str | Path, options: FitOptions | None = None, *, resume: bool = False,
        progress: bool | None = None, log=print, on_step=None) -> FitResult:
    """Fit a hairstyle to ``drawing`` and write every output to ``out`` (SPEC 5).

    ``on_step(step, history)`` is called after every main-stage step (for progress hooks);
    ``log`` receives the few lines a fit prints."""
    options = options or FitOptions()
    t_start = time.perf_counter()
    compiles = CompileClock.start()
    stop.check()  # a stop noted while an earlier fit of a batch wrote its outputs (report.py)
    out = Path(out)
    drawing = Path(drawing)
    options.check()
    check_writable_folder(out)  # a fit that could not write its results is refused at once, creating nothing
    src = open_source(drawing, options.mode, options.head_box, options.hair_mask, list(options.hair_layers) or None,
                      ANALYSIS_SIDE, log)
    full = src.full_size
    if src.scale < 1.0:
        log(f"{drawing}: {full[0]}x{full[1]} is over {ANALYSIS_SIDE} px a side; fitting it, and writing the "
            f"outputs, at {src.rgb.shape[1]}x{src.rgb.shape[0]}")
    log(describe(src))
    target = prepare_target(src.rgb, options.mode, src.head_box, options.size, name=str(drawing), hair=src.hair,
                            lines=src.lines, head=options.head,
                            tilt_deg=face_tilt(src, options.mode) if options.head == "cranium" else 0.0)
    if options.head == "cranium":
        box = ",".join(f"{v / src.scale:.0f}" for v in target.cranium_box)
        log(f"head: the cranium at {box} on the face's chin, tilted {target.tilt_deg:+.0f} deg")
    clock = _Clock(t_start)
    clock.lap("prepare")
    fingerprint = options.fingerprint(drawing.read_bytes())

    ckpt = load_checkpoint(out / CHECKPOINT, fingerprint, options.steps) if resume else None
    if ckpt is not None and ckpt.get("phase", "main") == "trials":
        log("resuming: the interrupted fit had not started its main stage; starting again")
        ckpt = None
    # The annealing schedule follows the steps the fit was started with (``planned``); a fit
    # resumed with more runs the extra steps at the schedule's final settings (extended()).
    planned = ckpt["planned"] if ckpt is not None else options.steps
    if options.init is not None:
        names = [("init", options.init)]
    elif ckpt is not None:
        names = [(ckpt["template"], template(ckpt["template"]))]
    elif options.template == "auto":
        names = [(n, template(n)) for n in TEMPLATES]
    else:
        names = [(options.template, template(options.template))]
    sizes = standard_sizes([st for n, st in names if n == "init"])
    body = options.body
    if body == "auto":
        body = "bust" if fitted_body(names[0][1], target, "auto") else "none"
        if body == "bust":
            log("body: the drawing shows a body under the chin; the hair may hang behind a bust there (--body none: not)")
    cands = [Candidate(n, st, target, sizes, options, body) for n, st in names]
    clock.lap("build")
    config = plan_config(cands, target)
    check_gradient_memory(config)  # before anything compiles (AdamStage checks again, as capacities grow)
    check_out(out)  # only once the options, the drawing (its box, its hair) and the memory are known to be good
    clock.lap("plan")
    history: list[dict] = []
    step = 0
    if ckpt is not None:
        cand = cands[0]
        saved = ckpt.get("config")
        if saved is not None and (saved["width"], saved["height"]) == target.work_size:
            config = RenderConfig(**saved)  # the capacities the fit had grown to, not planned again
        restore_initial(cand, ckpt)
        cand.stage = AdamStage(cand.problem, config, cand.p0)
        cand.stage.p, cand.stage.state = restore(ckpt, cand.stage.p, cand.stage.state)
        history, step = ckpt["history"], ckpt["step"]
        more = f", {options.steps - planned} more than it was started with" if options.steps > planned else ""
        log(f"resuming at step {step} of {options.steps} ({cand.name}{more})")

    bar = _progress(options.steps, progress)
    bar.update(step)
    cand = cands[0]
    # From here an interruption (Ctrl-C, SIGTERM: KeyboardInterrupt) at any moment writes a
    # checkpoint and the current style. Until the trials have picked a template and its shading
    # has been searched the checkpoint says so, and --resume does both again.
    phase = "trials" if ckpt is None else "main"
    try:
        if ckpt is None:
            cand, config, summary = _trials(cands, target, options, config, bar, log)
            history, step = cand.history, len(cand.history)
            clock.lap("trials")
            if options.refine and target.mode == "color":
                _search_shading(cand, config)
                clock.lap("search")
            phase = "main"
            bar.update(step)
            if summary:
                log(summary)
        bar.set_description(cand.name)
        for i in range(step, options.steps):
            if options.grow and i in grow_steps(planned) and all(e["step"] != i for e in cand.grown):
                _regrow(cand, target, i, log)  # not again when resumed at its step after it ran
            config = _step(cand, extended(i, planned), history, config, log)
            stop.check()  # a stop Python swallowed (diffhair.stop) counts from here
            bar.update(1)
            bar.set_postfix(loss=f"{history[-1]['total']:.4f}")
            if on_step is not None:
                on_step(i + 1, history)
            if (i + 1) % 25 == 0:
                save_progress(out, cand, history, i + 1, fingerprint, phase, config, planned)
    except KeyboardInterrupt:
        bar.close()
        if cand.stage is None:  # interrupted before its first step: its initial state
            cand.stage = AdamStage(cand.problem, config, cand.p0)
        save_progress(out, cand, history if phase == "main" else [], len(history) if phase == "main" else 0,
                       fingerprint, phase, config, planned)
        raise FitInterrupted(out) from None
    bar.close()
    save_progress(out, cand, history, options.steps, fingerprint, phase, config, planned)
    clock.lap("adam")

    try:  # the checkpoint holds every step: --resume does only what follows
        hair, shading = cand.stage.hair()
        hair, unbent = _unbend(cand, hair)  # before the trim, which then fits lengths and widths to it
        trimmed = {}
        if options.trim:
            hair, trimmed = trim.trim_tips(cand.layout, hair, _output_camera(target, cand.style), target.hair,
                                           initial=cand.template_hair)
            hair, more = _unbend(cand, hair)
            unbent = sorted(set(unbent) | set(more))
        clock.lap("trim")
        hair = _outside_head(cand, hair)
        w, h = target.size
        camera = _output_camera(target, cand.style)
        refine = {}
        if options.refine and target.mode == "color":
            candidates = shading_candidates(cand.layout, hair, shading, cand.camera, cand.problem.maps)
        else:
            candidates = []
        clock.lap("refine")
        # Planned for these views at the drawing's size, so none of them recompiles (the fit's
        # capacities scaled up are a bound for the worst view: from 64 px to 512, twelve times
        # the rows these need), and bucketed as the fit's are, so that fits of drawings alike
        # share the compiled render.
        renderer = Renderer(cand.layout, w, h, grow=True)
        fitting = renderer.plan_views([(hair, c.shading, camera) for c in candidates] or [(hair, shading, camera)],
                                      Sharpness.hard())
        renderer.config = bucketed(fitting, renderer.grid_tiles(), renderer.grid_tiles())
        check_memory(renderer.config)
        render = lambda sh: renderer(hair, sh, camera, Sharpness.hard())  # noqa: E731
        if candidates:
            shading, layers, refine = choose_shading(candidates, render, target.highlight)
        else:
            layers = render(shading)
        clock.lap("final_render")
        style = to_style(cand.style, cand.layout, hair, shading)
        stop.check()
        steps_done = {"trim": trimmed, "refine": refine, "grow": cand.grown, "unbent": unbent}
        result = _finish(out, target, cand, style, hair, layers, history, steps_done, options,
                         clock, config, src, fingerprint, compiles)
    except KeyboardInterrupt:
        raise FitInterrupted(out) from None
    log(f"fitted {cand.name} in {result.report['seconds']:.1f} s: hair IoU {result.report['hair_iou']:.3f}, "
        f"silhouette chamfer {result.report['silhouette_chamfer_px']:.2f} px -> {out}")
    return result


def _trials(cands: list[Candidate], target: Target, options: FitOptions, config: RenderConfig, bar, log
            ) -> tuple[Candidate, RenderConfig, str]:
    """Brief Adam trials of the candidates (:data:`TRIAL_STEPS`, then the close best two to
    :data:`TRIAL_FINAL_STEPS`); the best, the capacities as they ended, and a line saying so."""
    for c in cands:
        c.stage, c.history = AdamStage(c.problem, config, c.p0), []
    if len(cands) == 1:
        return cands[0], config, ""
    loss = {}

    def run(field: list[Candidate], n_steps: int) -> str:
        nonlocal config
        for c in field:
            bar.set_description(f"trial {c.name}")
            for i in range(len(c.history), min(n_steps, options.steps)):
                config = _step(c, schedule(i, options.steps), c.history, config, log)
                stop.check()
            loss[c.name] = _image_loss(c.history[-1], target.mode)
        return ", ".join(f"{c.name} {loss[c.name]:.5f}" for c in field)

    rounds = [run(cands, TRIAL_STEPS)]
    best = sorted(cands, key=lambda c: loss[c.name])[:2]
    if loss[best[1].name] <= TRIAL_CLOSE * loss[best[0].name]:
        rounds.append(run(best, TRIAL_FINAL_STEPS))
    chosen = min(best, key=lambda c: loss[c.name])
    return chosen, config, "template trials: " + "; then ".join(rounds) + f" -> {chosen.name}"


def _step(c: Candidate, sched, history: list, config: RenderConfig, log=print) -> RenderConfig:
    # A stop before the step's entry is in the history undoes the step, so a checkpoint's
    # parameters always match its history (a resumed fit is then the uninterrupted one, bit for
    # bit); the arrays are immutable, so keeping the old ones costs nothing.
    before, n = (c.stage.p, c.stage.state, c.stage.positions), len(history)
    try:
        loss, terms, stats = c.stage.step(sched, c.order())
        if overflow(stats):
            config = _grow(c, sched, config, stats, len(history), log)
        history.append({"total": loss, **terms, "level": sched.level})
    except KeyboardInterrupt:
        if len(history) == n:
            c.stage.p, c.stage.state, c.stage.positions = before
        raise
    return config


def grow_steps(planned: int) -> tuple[int, ...]:
    """The main-stage steps before which free strands are laid along uncovered hair: as the
    coarse level ends (the hair has taken the drawing's rough shape) and once more half-way
    through the finer ones (what the first strands grew into no longer shows as a gap)."""
    return tuple(int(round(f * planned)) for f in GROW_AT)


def _regrow(c: Candidate, target: Target, step: int, log) -> None:
    """One growth event (``fit/grow.py``): the strands it moves start again from their new
    place, which becomes their initial shape (the regularisers' reference), Adam's moments for
    them cleared. Everything is worked out first and then set at once, so an interruption
    leaves the candidate either before the event or after it (and a resumed fit runs it again
    or not, as the checkpoint's events say)."""
    hair, _ = c.stage.hair()
    grown_hair, grown = grow.regrow(c.layout, hair, c.camera, np.asarray(target.maps["hair"][0]) > 0.5)
    event = {"step": step, "strands": list(grown.strands), "regions": grown.regions, "lines": grown.lines,
             "gaps": grown.gaps, "uncovered_px": grown.uncovered_px}
    new = _initial_from(c, grown_hair, list(grown.strands)) if grown.strands else None
    log(f"{c.name}: {grown.line()}")
    if new is not None:
        c.hair0, c.problem, c.stage.p, c.stage.state = new
        # The next draw order from the grown strands, as a fit resumed here orders them.
        c.stage.problem, c.stage.positions = c.problem, None
    c.grown.append(event)


def _initial_from(c: Candidate, hair, strands: list[int]):
    """The candidate's initial shape, problem, parameters and Adam state with strands
    ``strands`` of ``hair`` as their initial shape and widths, their offsets zero and their Adam
    moments cleared (Adam's step count stays the fit's: their first steps are bias-corrected as
    late steps are); the other strands as they are."""
    idx = jnp.asarray(strands)
    p, st = c.stage.p, c.stage.state
    h0 = type(c.hair0)(c.hair0.points.at[idx].set(hair.points[idx]), c.hair0.widths.at[idx].set(hair.widths[idx]))
    problem = c.problem._replace(hair0=h0)
    p = eqx.tree_at(lambda q: (q.offset, q.log_width), p,
                    (p.offset.at[idx].set(0.0), p.log_width.at[idx].set(jnp.log(hair.widths[idx]))))
    clear = lambda m: eqx.tree_at(lambda q: (q.offset, q.log_width), m,  # noqa: E731
                                  (m.offset.at[idx].set(0.0), m.log_width.at[idx].set(0.0)))
    return h0, problem, p, st._replace(mu=clear(st.mu), nu=clear(st.nu))


def _grow(c: Candidate, sched, config: RenderConfig, stats, step: int, log) -> RenderConfig:
    """The shape grew past the planned capacities: plan again (one recompile), never drop."""
    hair, shading = c.stage.hair()
    r = Renderer(c.layout, config.width, config.height, config=config)
    bigger = bucketed(_larger(config, r.plan(hair, shading, c.camera, Sharpness.of(sched.sharpness), headroom=1.6)),
                       r.grid_tiles(), r.grid_tiles())
    c.stage.retarget(bigger)
    log(f"{c.name}: the hair outgrew the renderer's capacities at step {step} "
        f"({', '.join(f'{k} {int(stats[k])}' for k in ('dropped_splats', 'clipped_splats', 'dropped_strip_segments', 'dropped_groups') if int(stats[k]))}); "
        "planned larger ones (one recompile)")
    return bigger


def _search_shading(c: Candidate, config: RenderConfig) -> None:
    """Where the candidate's highlight lies apart from the drawn one, start Adam from the best
    light, tone boundaries and highlight parameters for its current geometry
    (``optimise.search_shading``): Adam's highlight term has no gradient until they overlap."""
    hair, shading = c.stage.hair()
    v = search_shading(c.layout, hair, shading, c.camera, c.problem.maps, max_groups=config.max_groups,
                       only_if_apart=True)
    c.stage.p = eqx.tree_at(lambda p: (p.light, p.hair_thresholds, p.weight, p.spec_threshold), c.stage.p,
                            (v.light, v.hair_thresholds, v.weight, v.spec_threshold))


def _unbend(c: Candidate, hair):
    """The fitted strands with no more turning than the starting style allows
    (:func:`losses.limit_turning`), and the strands that were unbent."""
    pts, unbent = losses.limit_turning(np.asarray(hair.points), np.asarray(c.hair0.points), c.layout.counts,
                                       c.layout.real_strands)
    return type(hair)(jnp.asarray(pts, hair.points.dtype), hair.widths), unbent


def _outside_head(c: Candidate, hair):
    """The fitted strands with any spline sample left inside the head moved out (the same
    settle that initialises styles; strands already outside are unchanged)."""
    from diffhair.physics import settle

    pts = settle(np.asarray(hair.points), c.layout.counts, c.layout.head_center, float(c.layout.head_radius))
    return type(hair)(jnp.asarray(pts, hair.points.dtype), hair.widths)


#: The terms by which the trials compare templates: the hair's shape (its coverage and lines).
#: The trials run before the shading search, so the tones and the highlight are still the
#: template's own light's; at 24 steps the highlight term was three fifths of bob's loss on the
#: bob drawing, and, with the compiler's rounding alone changed, half again as large, enough to
#: pick spiky there (hair IoU 0.956 against bob's 0.971).
TRIAL_TERMS = ("coverage", "outline")


def _image_loss(h: dict, mode: str) -> float:
    """How well a trial's hair matches the drawing's: :data:`TRIAL_TERMS`, by their weights."""
    w = WEIGHTS[mode]
    return sum(w[k] * h[k] for k in TRIAL_TERMS)


def _output_camera(target: Target, style: Style):
    """The fit's view at the drawing's size."""
    w, h = target.size
    return head_camera(w, h, head_center=style.head_center, head_radius=style.head_radius,
                       head_box=target.cranium_box, roll_deg=target.tilt_deg)


def _finish(out: Path, target: Target, cand: Candidate, style: Style, hair, layers, history, steps: dict,
            options: FitOptions, clock: "_Clock", config: RenderConfig, src: Source, fingerprint: dict,
            compiles: CompileClock) -> FitResult:
    """Score the ``layers`` rendered at the drawing's size and write every output (``steps``:
    the reports of the steps after Adam, by name)."""
    w, h = target.size
    metrics = score(np.asarray(layers.coverage), np.asarray(layers.outline), np.asarray(layers.highlight),
                    target.hair, target.lines, target.highlight)
    geo = losses.plausibility(np.asarray(hair.points), cand.layout.counts, style.head_center, style.head_radius)
    # Each strand against its initial shape: the template's, or where it grew, the grown one.
    base = losses.plausibility(np.asarray(cand.hair0.points), cand.layout.counts, style.head_center,
                               style.head_radius)
    real = cand.layout.real_strands
    rep = {
        **metrics,
        "seconds": time.perf_counter() - clock.start,
        "timings_s": clock.laps,
        "compile_s": compiles.seconds(),  # of the seconds: tracing, lowering, compiling, compile-cache reads
        "peak_memory_mb": peak_memory_mb(),  # the process's peak resident memory (diffhair.runtime)
        "steps": len(history),
        "template": cand.name,
        "mode": target.mode,
        "drawing_size": list(src.full_size),
        "output_size": [w, h],  # the drawing's, or smaller for drawings over ANALYSIS_SIDE (docs/limits.md)
        "working_size": list(target.work_size),
        "head_box": list(target.head_box),
        "cranium_box": [round(v, 1) for v in target.cranium_box],  # the head sphere's image (fit/head.py)
        "tilt_deg": round(target.tilt_deg, 1),  # the face's, from its eyes (0 where none were found)
        "body": "bust" if len(style.body) else "none",  # the capsules under the head (fit --body)
        "head_box_source": src.box_source,  # given, found (face.py) or default
        "segmentation": {"source": src.hair_source, "confidence": src.confidence},
        "palette": {k: [list(map(float, c)) for c in v] for k, v in target.palette.items()
                    if k != "hair_area" and isinstance(v, list)},
        **steps,
        "plausibility": {
            "points_inside_head": geo["inside_head"],
            "length_ratio": [float(x) for x in _range(geo["length"][real] / np.maximum(base["length"][real], 1e-9))],
            "turning_change_rad": [float(x) for x in _range(geo["turning"][real] - base["turning"][real])],
        },
        "options": {k: v for k, v in fingerprint.items() if k != "drawing"} | {"steps": options.steps},
        "drawing_sha256": fingerprint["drawing"],
        "loss_history": {k: [float(hh[k]) for hh in history] for k in ("total",) + TERMS},
    }
    report.write_outputs(out, target, style, layers, rep, src.full_size)
    return FitResult(style, rep, target, layers)


class _Clock:
    def __init__(self, start: float):
        self.start = self.last = start
        self.laps: dict[str, float] = {}

    def lap(self, name: str) -> None:
        now = time.perf_counter()
        self.laps[name] = round(now - self.last, 3)
        self.last = now


def _range(x: np.ndarray) -> tuple[float, float]:
    return (float(np.min(x)), float(np.max(x))) if len(x) else (1.0, 1.0)


def _progress(total: int, enabled: bool | None):
    from tqdm import tqdm

    if enabled is None:
        enabled = sys.stderr.isatty()
    return tqdm(total=total, disable=not enabled, unit="step", dynamic_ncols=True, leave=False)


__all__ = ["FitInterrupted", "FitOptions", "FitResult", "fit"]
