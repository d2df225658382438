"""``fit``: a drawing in, a fitted style and its report out (SPEC 3 and 5).

    load + prepare target -> initial styles (a template, every template, or a style file),
    coloured from the drawing's palette and padded to one size -> brief Adam trials, keep the
    best -> Adam coarse to fine -> strand tips the drawing does not show cut back ->
    Levenberg-Marquardt on the shading -> renders, metrics and plots at the drawing's resolution.

Interrupting (Ctrl-C, SIGTERM) writes a checkpoint and the current style; ``resume=True``
continues from the checkpoint.
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from diffhair import stop
from diffhair.camera import head_camera
from diffhair.errors import DiffhairError
from diffhair.io import atomic_write_bytes
from diffhair.model import build, model_sizes, pad_model, particles_jit, to_style
from diffhair.order import draw_order
from diffhair.runtime import CompileClock, peak_memory_mb
from diffhair.render.pipeline import Renderer, RenderConfig, Sharpness, _larger, overflow
from diffhair.render.tiles import TileGrid
from diffhair.style import Style, save_style, style_to_dict
from diffhair.templates import TEMPLATES, template

from . import grow, losses, report, trim
from .metrics import score
from .optimise import (TERMS, WEIGHTS, AdamStage, Problem, check_gradient_memory, extended, schedule,
                       search_shading, shading_candidates)
from .head import BODIES, fitted_body
from .params import FitParams
from .refine import choose_shading
from .source import Source, describe, face_tilt, open_source
from .target import ANALYSIS_SIDE, Target, prepare_target

CHECKPOINT = "checkpoint.npz"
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
class FitOptions:
    mode: str = "color"
    head_box: tuple[float, float, float, float] | None = None  # drawing pixels; None: default framing
    template: str = "auto"  # a template name, or "auto"
    init: Style | None = None  # start from this style instead of a template
    steps: int = 150
    size: int = 256  # working resolution (longer side)
    seed: int = 0
    refine: bool = True  # Levenberg-Marquardt on the shading after Adam
    trim: bool = True  # cut back strand tips the drawing does not show (fit/trim.py)
    weights: dict = field(default_factory=dict)  # overrides of optimise.WEIGHTS
    hair_mask: str | None = None  # a user's hair mask (PNG, white = hair) instead of the segmentation's
    hair_layers: tuple[str, ...] = ()  # names of the hair layers of a PSD/ORA drawing (default: by name)
    head: str = "face"  # face: the head sphere fills the face box; cranium: fit/head.py's skull and tilt
    body: str = "none"  # none; bust: a neck and shoulders under the head; auto: the bust where drawn (fit/head.py)
    grow: bool = True  # lay strands the silhouette does not need along drawn hair nothing covers (fit/grow.py)

    def check(self) -> None:
        """DiffhairError, naming the option, for a value no fit takes."""
        if self.mode not in ("color", "lines"):
            raise DiffhairError(f"--mode {self.mode}: expected color or lines")
        if self.steps < 1 or self.steps > 100_000:
            raise DiffhairError(f"--steps {self.steps}: expected 1 to 100000")
        if not 32 <= self.size <= 2048:
            raise DiffhairError(f"--size {self.size}: expected 32 to 2048 working pixels")
        if self.template != "auto" and self.template not in TEMPLATES:
            raise DiffhairError(f"--template {self.template}: expected auto or one of {', '.join(TEMPLATES)}")
        if self.body not in BODIES:
            raise DiffhairError(f"--body {self.body}: expected one of {', '.join(BODIES)}")
        if not 0 <= self.seed < 2**32:
            raise DiffhairError(f"--seed {self.seed}: expected 0 to {2**32 - 1}")

    def fingerprint(self, drawing: bytes) -> dict:
        # Not ``steps``: a fit resumes with more steps than it was started with (fit/run.py's
        # ``planned``), so the checkpoint records its own.
        d = {k: v for k, v in asdict(self).items() if k not in ("init", "steps")}
        d["init"] = hashlib.sha256(json.dumps(style_to_dict(self.init)).encode()).hexdigest() if self.init else None
        d["drawing"] = hashlib.sha256(drawing).hexdigest()
        d["head_box"] = list(self.head_box) if self.head_box else None
        d["hair_layers"] = list(self.hair_layers)
        if self.hair_mask:  # the mask's pixels, not its name
            d["hair_mask"] = hashlib.sha256(Path(self.hair_mask).read_bytes()).hexdigest()
        d["code"] = code_version()
        return d


@functools.cache
def code_version() -> str:
    """diffhair's version and a hash of the source it runs (the package and its fit): a
    checkpoint resumes only under the code that wrote it, as the resumed fit must be the
    uninterrupted one bit for bit."""
    import diffhair

    return f"{diffhair.__version__}+{source_hash(Path(diffhair.__file__).parent, Path(__file__).parent)}"


def source_hash(*folders: Path) -> str:
    """A short hash of the Python and GLSL files under ``folders`` (names and contents)."""
    h = hashlib.sha256()
    for folder in folders:
        for path in sorted(folder.rglob("*")):
            if path.suffix in (".py", ".glsl", ".vert", ".frag") and path.is_file():
                h.update(path.relative_to(folder).as_posix().encode() + b"\0" + path.read_bytes())
    return h.hexdigest()[:12]


@dataclass
class FitResult:
    style: Style
    report: dict
    target: Target
    layers: object  # final Layers at the drawing's resolution


# ----------------------------------------------------------------------------- set-up


def _palette_style(style: Style, target: Target) -> Style:
    """The initial style coloured from the drawing: hair tones, highlight, lines, skin."""
    pal = target.palette
    sh = style.shading
    tones = sh.hair_tones
    hair = [tuple(float(x) for x in c) for c in pal.get("hair", [])]
    if hair:
        k = len(tones.colors)
        # Keep the template's tone count; spread the drawing's tones (dark to light) over it.
        pick = np.round(np.linspace(0, len(hair) - 1, k)).astype(int)
        tones = type(tones)(list(tones.thresholds), [hair[i] for i in pick])
    spec = sh.specular
    if pal.get("highlight"):
        spec = type(spec)(**{**asdict(spec), "color": tuple(float(x) for x in pal["highlight"][0])})
    outline = sh.outline
    if pal.get("line"):
        outline = type(outline)(outline.threshold, tuple(float(x) for x in pal["line"][0]))
    skin = sh.skin_tones
    if pal.get("skin"):
        s = np.asarray(pal["skin"][0])
        k = len(skin.colors)
        skin = type(skin)(list(skin.thresholds), [tuple(float(x) for x in s * (0.85 + 0.15 * i / max(k - 1, 1)))
                                                  for i in range(k)])
    shading = type(sh)(**{**{f: getattr(sh, f) for f in sh.__dataclass_fields__}, "hair_tones": tones,
                          "specular": spec, "outline": outline, "skin_tones": skin})
    return style.replace(shading=shading)


@functools.lru_cache(maxsize=1)
def _template_sizes() -> tuple[tuple[int, int, int], ...]:
    return tuple(model_sizes(template(n)) for n in TEMPLATES)


def _standard_sizes(styles: list[Style]) -> tuple[int, int, int]:
    """Strands, control points and specular samples that every template (and these styles) fits in."""
    sizes = list(_template_sizes()) + [model_sizes(st) for st in styles]
    return tuple(int(max(s[i] for s in sizes)) for i in range(3))


def _bucket(x: int, m: int = 16) -> int:
    """Round a capacity up to a step of a geometric ladder (ratio sqrt 2), so nearby fits share
    compiled steps."""
    if x <= m:
        return m
    k = math.ceil(2 * math.log2(x / m))
    return int(m * math.ceil(2 ** (k / 2)))


def _bucketed(c: RenderConfig, n_tiles: int, strip_tiles: int) -> RenderConfig:
    from dataclasses import replace

    # One more tile of span than planned: a splat that grows past it is clipped, which forces a
    # recompile mid-fit (seen on the bob drawing at step 97 of 150).
    return replace(c, span=c.span + 1, max_rows=_bucket(c.max_rows), max_tiles=min(_bucket(c.max_tiles), n_tiles),
                   max_chunks=_bucket(c.max_chunks, 2), max_groups=_bucket(c.max_groups),
                   # Strips are cheap and change most as the highlight moves: twice the room.
                   strip_max_rows=_bucket(2 * c.strip_max_rows, 8),
                   strip_max_tiles=min(_bucket(2 * c.strip_max_tiles, 8), strip_tiles),
                   strip_max_chunks=_bucket(2 * c.strip_max_chunks, 2))


class Candidate:
    """One initial style, built, coloured and padded, with its Adam stage."""

    def __init__(self, name: str, style: Style, target: Target, sizes, options: FitOptions, body: str = "none"):
        """``body``: ``bust`` or ``none`` (``auto`` decided once for all candidates)."""
        self.name = name
        self.style = _palette_style(style, target)
        if body == "bust" or options.init is None:  # an --init style keeps its own body unless asked for a bust
            self.style = self.style.replace(body=fitted_body(self.style, target, body))
        layout, hair, shading = build(self.style)
        self.layout, self.hair0 = pad_model(layout, hair, *sizes)
        self.template_hair = self.hair0  # hair0 changes where strands grow (_initial_from); the trim's floor does not
        self.grown: list[dict] = []  # the growth events, for the report
        self.shading0 = shading
        w, h = target.work_size
        self.camera = head_camera(w, h, head_center=self.style.head_center, head_radius=self.style.head_radius,
                                  head_box=target.work_cranium_box(), roll_deg=target.tilt_deg)
        weights = {**WEIGHTS[target.mode], **options.weights}
        maps = {k: jnp.asarray(v) for k, v in target.maps.items()}
        self.problem = Problem(self.layout, self.hair0, self.shading0, self.camera, maps,
                               {k: jnp.asarray(weights[k], jnp.float32) for k in TERMS})
        self.p0 = FitParams.start(self.hair0, self.shading0)
        rng = np.random.default_rng(options.seed)
        jitter = 1e-3 * rng.standard_normal(self.p0.offset.shape)
        self.p0 = FitParams(**{**vars(self.p0), "offset": jnp.asarray(jitter, self.p0.offset.dtype)})
        self.stage: AdamStage | None = None

    def order(self) -> np.ndarray:
        """Draw order of the current parameters (from the last step's particle positions)."""
        pos = self.stage.positions
        if pos is None:
            hair, _ = self.stage.hair()
            pos = particles_jit(self.layout, hair).position
        return draw_order(self.layout, np.asarray(pos), np.asarray(self.camera.eye)).astype(np.int32)


def _plan(cands: list[Candidate], target: Target) -> RenderConfig:
    w, h = target.work_size
    renderer = Renderer(cands[0].layout, w, h)
    sharp = Sharpness.soft()
    config = None
    for c in cands:
        renderer.layout = c.layout
        one = renderer.plan(c.hair0, c.shading0, c.camera, sharp, headroom=2.0)
        config = one if config is None else _larger(config, one)
    n_tiles = renderer.grid_tiles()
    return _bucketed(config, n_tiles, n_tiles)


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

    ckpt = _load_checkpoint(out / CHECKPOINT, fingerprint, options.steps) if resume else None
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
    sizes = _standard_sizes([st for n, st in names if n == "init"])
    body = options.body
    if body == "auto":
        body = "bust" if fitted_body(names[0][1], target, "auto") else "none"
        if body == "bust":
            log("body: the drawing shows a body under the chin; the hair may hang behind a bust there (--body none: not)")
    cands = [Candidate(n, st, target, sizes, options, body) for n, st in names]
    clock.lap("build")
    config = _plan(cands, target)
    check_gradient_memory(config)  # before anything compiles (AdamStage checks again, as capacities grow)
    _check_out(out)  # only once the options, the drawing (its box, its hair) and the memory are known to be good
    clock.lap("plan")
    history: list[dict] = []
    step = 0
    if ckpt is not None:
        cand = cands[0]
        saved = ckpt.get("config")
        if saved is not None and (saved["width"], saved["height"]) == target.work_size:
            config = RenderConfig(**saved)  # the capacities the fit had grown to, not planned again
        _restore_initial(cand, ckpt)
        cand.stage = AdamStage(cand.problem, config, cand.p0)
        cand.stage.p, cand.stage.state = _restore(ckpt, cand.stage.p, cand.stage.state)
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
                _save_progress(out, cand, history, i + 1, fingerprint, phase, config, planned)
    except KeyboardInterrupt:
        bar.close()
        if cand.stage is None:  # interrupted before its first step: its initial state
            cand.stage = AdamStage(cand.problem, config, cand.p0)
        _save_progress(out, cand, history if phase == "main" else [], len(history) if phase == "main" else 0,
                       fingerprint, phase, config, planned)
        raise FitInterrupted(out) from None
    bar.close()
    _save_progress(out, cand, history, options.steps, fingerprint, phase, config, planned)
    clock.lap("adam")

    try:  # the checkpoint holds every step: --resume does only what follows
        hair, shading = cand.stage.hair()
        trimmed = {}
        if options.trim:
            hair, trimmed = trim.trim_tips(cand.layout, hair, _output_camera(target, cand.style), target.hair,
                                           initial=cand.template_hair)
        clock.lap("trim")
        hair = _outside_head(cand, hair)
        w, h = target.size
        renderer = Renderer(cand.layout, w, h, config=_scaled(config, w, h), grow=True)
        camera = _output_camera(target, cand.style)
        render = lambda sh: renderer(hair, sh, camera, Sharpness.hard())  # noqa: E731
        refine = {}
        if options.refine and target.mode == "color":
            candidates = shading_candidates(cand.layout, hair, shading, cand.camera, cand.problem.maps)
            clock.lap("refine")
            shading, layers, refine = choose_shading(candidates, render, target.highlight)
        else:
            clock.lap("refine")
            layers = render(shading)
        clock.lap("final_render")
        style = to_style(cand.style, cand.layout, hair, shading)
        stop.check()
        steps_done = {"trim": trimmed, "refine": refine, "grow": cand.grown}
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
    event = {"step": step, "strands": list(grown.strands), "regions": grown.regions, "gaps": grown.gaps,
             "uncovered_px": grown.uncovered_px}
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
    bigger = _bucketed(_larger(config, r.plan(hair, shading, c.camera, Sharpness.of(sched.sharpness), headroom=1.6)),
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


def _outside_head(c: Candidate, hair):
    """The fitted strands with any spline sample left inside the head moved out (the same
    settle that initialises styles; strands already outside are unchanged)."""
    from diffhair.physics import settle

    pts = settle(np.asarray(hair.points), c.layout.counts, c.layout.head_center, float(c.layout.head_radius))
    return type(hair)(jnp.asarray(pts, hair.points.dtype), hair.widths)


def _image_loss(h: dict, mode: str) -> float:
    """How well a trial matches the drawing: the image terms of the mode, by their weights."""
    w = WEIGHTS[mode]
    return sum(w[k] * h[k] for k in ("coverage", "outline", "tone", "highlight"))


def _scaled(config: RenderConfig, w: int, h: int) -> RenderConfig:
    """Capacities for the same view at a larger size, without probing it: a tile of the larger
    image lies inside one tile of the smaller, so it holds no more splats; the number of tiles
    and rows grows at most with the area, the span with the side."""
    from dataclasses import replace

    k = max(w / config.width, h / config.height)
    n_tiles = TileGrid(w, h).n_tiles
    area = math.ceil(k * k) + 1
    return replace(config, width=w, height=h, max_rows=config.max_rows * area,
                   max_tiles=min(config.max_tiles * area, n_tiles), span=math.ceil(config.span * k) + 1,
                   strip_max_rows=config.strip_max_rows * area,
                   strip_max_tiles=min(config.strip_max_tiles * area, n_tiles),
                   strip_span=math.ceil(config.strip_span * k) + 1)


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


# ----------------------------------------------------------------------------- files


def _check_out(out: Path) -> None:
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise DiffhairError(f"--out {out}: cannot create the folder ({e.strerror or e})") from None
    if not out.is_dir():
        raise DiffhairError(f"--out {out}: not a folder")
    probe = out / ".diffhair-write-test"
    try:
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as e:
        raise DiffhairError(f"--out {out}: folder is not writable ({e.strerror or e})") from None


def _save_progress(out: Path, cand: Candidate, history: list, step: int, fingerprint: dict, phase: str,
                   config: RenderConfig, planned: int) -> None:
    """The checkpoint, then the style it holds: wherever a checkpoint is, a style.json of at
    least that progress is beside it (both written atomically), and no earlier fit's outputs."""
    report.clear_outputs(out)
    _save_checkpoint(out, cand, history, step, fingerprint, phase, config, planned)
    hair, shading = cand.stage.hair()
    save_style(to_style(cand.style, cand.layout, hair, shading), out / "style.json")


def _save_checkpoint(out: Path, cand: Candidate, history: list, step: int, fingerprint: dict,
                     phase: str = "main", config: RenderConfig | None = None, planned: int | None = None) -> None:
    import io

    p_leaves = jax.tree.leaves(cand.stage.p)
    s_leaves = jax.tree.leaves(cand.stage.state)
    arrays = {f"p{i}": np.asarray(x) for i, x in enumerate(p_leaves)}
    arrays |= {f"s{i}": np.asarray(x) for i, x in enumerate(s_leaves)}
    # The initial shape as growth left it (the offsets are from it), and what grew.
    arrays |= {"h0_points": np.asarray(cand.hair0.points), "h0_widths": np.asarray(cand.hair0.widths)}
    meta = {"fingerprint": fingerprint, "template": cand.name, "step": step, "history": history,
            "planned": planned if planned is not None else step,
            "phase": phase, "n_p": len(p_leaves), "n_s": len(s_leaves), "grown": cand.grown,
            # the renderer's capacities as they stood: a resumed fit runs the very same programs
            "config": asdict(config) if config is not None else None}
    buf = io.BytesIO()
    np.savez(buf, meta=np.frombuffer(json.dumps(meta).encode(), np.uint8), **arrays)
    atomic_write_bytes(out / CHECKPOINT, buf.getvalue())


def resumable(path: Path, options: FitOptions, fingerprint: dict) -> bool:
    """Whether ``fit(..., resume=True)`` would continue the checkpoint at ``path`` (one of this
    very fit, under this code, that these options' steps continue)."""
    try:
        return _load_checkpoint(path, fingerprint, options.steps) is not None
    except DiffhairError:
        return False


def _load_checkpoint(path: Path, fingerprint: dict, steps: int) -> dict | None:
    import zipfile

    if not path.exists():
        raise DiffhairError(f"--resume: no checkpoint at {path}")
    try:
        with open(path, "rb") as f, np.load(f, allow_pickle=False) as z:  # closed even when not a zip
            meta = json.loads(bytes(z["meta"]).decode())
            _check_code(path, meta, fingerprint)  # first: another version's metadata may differ
            _check_checkpoint_meta(meta)
            meta["p"] = [z[f"p{i}"] for i in range(meta["n_p"])]
            meta["s"] = [z[f"s{i}"] for i in range(meta["n_s"])]
            meta["h0"] = (z["h0_points"], z["h0_widths"]) if {"h0_points", "h0_widths"} <= set(z.files) else None
    except (OSError, ValueError, KeyError, TypeError, UnicodeDecodeError, zipfile.BadZipFile, EOFError) as e:
        raise DiffhairError(f"--resume: {path} is not a diffhair checkpoint ({e})") from None
    if meta["fingerprint"] != fingerprint:
        diff = sorted(k for k in fingerprint if meta["fingerprint"].get(k) != fingerprint[k])
        raise DiffhairError(f"--resume: {path} belongs to another fit (differs in {', '.join(diff)})")
    least = max(meta["planned"], meta["step"])
    if steps < least:
        raise DiffhairError(f"--resume: {path} is a fit of {meta['planned']} steps that has done {meta['step']}; "
                            f"--steps {steps} would not continue it (give --steps {least} or more)")
    return meta


def _check_code(path: Path, meta, fingerprint: dict) -> None:
    """Refuse a checkpoint of other code (the resumed fit would not be the uninterrupted one)."""
    theirs = meta.get("fingerprint") if isinstance(meta, dict) else None
    theirs = theirs.get("code") if isinstance(theirs, dict) else None
    if theirs != fingerprint["code"]:
        raise DiffhairError(f"--resume: {path} was written by another version of diffhair "
                            f"({theirs or 'an older one'}, this is {fingerprint['code']}); fit again without --resume")


def _check_checkpoint_meta(meta) -> None:
    """A checkpoint's metadata as ``_save_checkpoint`` writes it, or ValueError/TypeError."""
    if not isinstance(meta, dict):
        raise TypeError(f"metadata is a JSON {type(meta).__name__}, not an object")
    kinds = {"fingerprint": dict, "template": str, "step": int, "history": list, "phase": str, "planned": int,
             "n_p": int, "n_s": int}
    for key, kind in kinds.items():
        if not isinstance(meta.get(key), kind) or isinstance(meta.get(key), bool):
            raise TypeError(f"metadata {key!r} is missing or not a {kind.__name__}")
    if meta["phase"] not in ("trials", "main"):
        raise ValueError(f"metadata phase {meta['phase']!r}")
    if not 0 <= meta["step"] <= 100_000 or len(meta["history"]) != meta["step"]:
        raise ValueError(f"step {meta['step']} with {len(meta['history'])} steps of history")
    if not 1 <= meta["planned"] <= 100_000:
        raise ValueError(f"a fit planned for {meta['planned']} steps")
    if not all(isinstance(h, dict) and all(isinstance(v, (int, float)) for v in h.values()) for h in meta["history"]):
        raise TypeError("history entries are not objects of numbers")
    if not (0 < meta["n_p"] < 1000 and 0 < meta["n_s"] < 1000):
        raise ValueError(f"{meta['n_p']} parameter and {meta['n_s']} state arrays")
    grown = meta.get("grown", [])
    if not isinstance(grown, list) or not all(isinstance(e, dict) and type(e.get("step")) is int for e in grown):
        raise TypeError("metadata 'grown' is not a list of growth events")
    config = meta.get("config")
    if config is not None:
        fields = set(RenderConfig.__dataclass_fields__)
        if not isinstance(config, dict) or set(config) != fields or not all(
                type(v) is int and 0 < v <= 1 << 26 for v in config.values()):
            raise ValueError("renderer capacities are not RenderConfig's positive integers")


def _restore(ckpt: dict, p, state):
    def fill(tree, leaves):
        treedef = jax.tree.structure(tree)
        old = jax.tree.leaves(tree)
        if len(old) != len(leaves) or any(np.shape(a) != np.shape(b) for a, b in zip(old, leaves)):
            raise DiffhairError("--resume: the checkpoint does not match this version's model")
        return jax.tree.unflatten(treedef, [jnp.asarray(b, dtype=jnp.asarray(a).dtype) for a, b in zip(old, leaves)])

    return fill(p, ckpt["p"]), fill(state, ckpt["s"])


def _restore_initial(c: Candidate, ckpt: dict) -> None:
    """The candidate's initial shape as the checkpointed fit had grown it."""
    if ckpt["h0"] is None or ckpt["h0"][0].shape != c.hair0.points.shape or ckpt["h0"][1].shape != c.hair0.widths.shape:
        raise DiffhairError("--resume: the checkpoint does not hold this model's initial shape (h0_points, h0_widths)")
    points, widths = ckpt["h0"]
    c.hair0 = type(c.hair0)(jnp.asarray(points, c.hair0.points.dtype), jnp.asarray(widths, c.hair0.widths.dtype))
    c.problem = c.problem._replace(hair0=c.hair0)
    c.grown = list(ckpt.get("grown", []))


def _progress(total: int, enabled: bool | None):
    from tqdm import tqdm

    if enabled is None:
        enabled = sys.stderr.isatty()
    return tqdm(total=total, disable=not enabled, unit="step", dynamic_ncols=True, leave=False)


__all__ = ["FitInterrupted", "FitOptions", "FitResult", "fit"]
