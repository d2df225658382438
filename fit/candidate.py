"""A fit's starting points: each initial style (a template, every template, or the user's)
coloured from the drawing's palette, built and padded to the sizes every candidate fits in, with
its camera and its Adam problem; and the renderer's capacities planned once for all of them."""

from __future__ import annotations

import functools
import math
from dataclasses import asdict

import jax.numpy as jnp
import numpy as np

from diffhair.camera import head_camera
from diffhair.model import build, model_sizes, pad_model, particles_jit
from diffhair.order import draw_order
from diffhair.render.pipeline import Renderer, RenderConfig, Sharpness, _larger
from diffhair.style import Style
from diffhair.templates import TEMPLATES, template

from .head import fitted_body
from .optimise import TERMS, WEIGHTS, AdamStage, Problem
from .options import FitOptions
from .params import FitParams
from .target import Target


def palette_style(style: Style, target: Target) -> Style:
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


def standard_sizes(styles: list[Style]) -> tuple[int, int, int]:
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


def bucketed(c: RenderConfig, n_tiles: int, strip_tiles: int) -> RenderConfig:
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
        self.style = palette_style(style, target)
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


def plan_config(cands: list[Candidate], target: Target) -> RenderConfig:
    w, h = target.work_size
    renderer = Renderer(cands[0].layout, w, h)
    sharp = Sharpness.soft()
    config = None
    for c in cands:
        renderer.layout = c.layout
        one = renderer.plan(c.hair0, c.shading0, c.camera, sharp, headroom=2.0)
        config = one if config is None else _larger(config, one)
    n_tiles = renderer.grid_tiles()
    return bucketed(config, n_tiles, n_tiles)
