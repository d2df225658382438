"""The two optimisation stages (SPEC 3).

* :class:`AdamStage`: coarse to fine with optax's Adam on every fitted parameter. The target
  walks down its Gaussian pyramid while the renderer sharpens, all inside one compiled step
  (levels and sharpness are arrays), so a whole fit compiles its step once.
* :func:`shading_candidates` (optimistix, Levenberg-Marquardt): with the geometry fixed, the light
  direction, tone thresholds and highlight parameters are refined on a reduced residual, one
  entry per visible particle and specular sample, no image: does each specular sample's soft
  membership match the drawing's highlight where it lands, and does each particle's tone match
  the drawing's tone there. A handful of parameters by a few thousand residuals gives an exact
  Jacobian by forward mode, where a dense Jacobian of every pixel by every parameter would not fit.
  The fit renders the candidates and keeps the best (``fit/refine.py``).
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax
from scipy import ndimage
import optimistix as optx

from diffhair.camera import Camera
from diffhair.model import HairLayout, HairParams, ShadingParams, particles, particles_jit
from diffhair.errors import DiffhairError
from diffhair.render.pipeline import RenderConfig, Sharpness, memory_limit, pixel_slots, render_layers
from diffhair.render.shade import smoothstep01, specular_term

from . import losses
from .footprints import HEAD, discs, head_hits, particle_footprints
from .params import FitParams, assemble, increasing

#: Image terms and regularisers, in the order of the loss history.
TERMS = ("coverage", "outline", "tone", "highlight", "smooth", "length", "head", "depth", "stray")

#: Default weights per mode; line art has no tones or highlight to match.
WEIGHTS = {
    "color": dict(coverage=1.0, outline=0.05, tone=0.3, highlight=0.15, smooth=20.0, length=2.0, head=200.0,
                  depth=0.5, stray=0.01),
    "lines": dict(coverage=1.0, outline=0.15, tone=0.0, highlight=0.0, smooth=20.0, length=2.0, head=200.0,
                  depth=0.5, stray=0.01),
}

#: Adam step sizes per fitted leaf (world units for points: the head radius is 1).
STEP_SIZES = dict(offset=0.012, log_width=0.01, light=0.02, hair_thresholds=0.01, hair_colors=0.01,
                  weight=0.01, log_shininess=0.02, spec_threshold=0.004)


class Problem(NamedTuple):
    """Everything a loss evaluation reads besides the fitted parameters (all arrays)."""

    layout: HairLayout
    hair0: HairParams
    shading0: ShadingParams
    camera: Camera
    maps: dict
    weights: dict


def total_loss(p: FitParams, problem: Problem, config: RenderConfig, sharp: Sharpness, order, level):
    hair, shading = assemble(p, problem.layout, problem.hair0, problem.shading0)
    layers = render_layers(problem.layout, config, hair, shading, problem.camera, sharp, order)
    m = problem.maps
    terms = {
        "coverage": losses.coverage_loss(layers.coverage, m["hair"][level], m["hair_dt"]),
        "outline": losses.outline_loss(layers.outline, m["line_dt"]),
        "tone": losses.tone_loss(layers.diffuse, layers.coverage, m["tone"], m["tone_mask"]),
        "highlight": losses.highlight_loss(layers.highlight, m["highlight"][level]),
        "smooth": losses.smoothness(hair, problem.hair0, problem.layout),
        "length": losses.length_change(hair, problem.hair0, problem.layout),
        "head": losses.head_penetration(hair, problem.layout),
        "depth": losses.depth_change(hair, problem.hair0, problem.camera.rotation[2]),
        "stray": losses.straying(hair, problem.hair0),
    }
    total = sum(problem.weights[k] * v for k, v in terms.items())
    return total, (terms, layers.stats)


@functools.lru_cache(maxsize=8)
def _step_fn(config: RenderConfig):
    """One Adam step, compiled once per render configuration (shared by every fit of that size)."""
    adam = optax.scale_by_adam()

    @jax.jit
    def step(p, state, problem, sharp, order, level, lr, scales):
        (loss, (terms, stats)), g = jax.value_and_grad(total_loss, has_aux=True)(p, problem, config, sharp,
                                                                                 order, level)
        g = jax.tree.map(lambda x: jnp.where(jnp.isfinite(x), x, 0.0), g)
        updates, state = adam.update(g, state, p)
        p = jax.tree.map(lambda x, u, s: x - lr * s * u, p, updates, scales)
        # The new particle positions, for the host's draw order of the next step.
        hair, _ = assemble(p, problem.layout, problem.hair0, problem.shading0)
        return p, state, loss, terms, stats, particles(problem.layout, hair).position

    return step, adam


class Schedule(NamedTuple):
    """Where a step is in the coarse-to-fine walk."""

    level: int  # pyramid level (2 coarse .. 0 fine)
    sharpness: float  # renderer sharpness, 0 soft .. 1 hard
    lr: float  # step size factor


#: Sharpness the render reaches at the end of the Adam stage (0 soft .. 1 hard). Sharper
#: endings were tried: they shorten the reach of the silhouette's gradients and fitted the
#: example drawings worse.
FINAL_SHARPNESS = 0.6


def schedule(step: int, total: int, levels: int = 3) -> Schedule:
    """Coarse first: the first 35 % at the top pyramid level with the softest render, the next
    35 % one level down, the rest at full resolution, sharpening to :data:`FINAL_SHARPNESS`; the
    step size decays by a cosine to a tenth."""
    f = step / max(total, 1)
    level = levels - 1 if f < 0.35 else (levels - 2 if f < 0.7 else 0)
    level = max(level, 0)
    sharp = FINAL_SHARPNESS * min(1.0, f / 0.85)
    return Schedule(level, sharp, 0.1 + 0.9 * 0.5 * (1.0 + math.cos(math.pi * min(f, 1.0))))


def extended(step: int, planned: int) -> Schedule:
    """The schedule of a fit started for ``planned`` steps and continued past them (``--resume``
    with more ``--steps``): the extra steps run at the final settings, so the first ``planned``
    steps are the fit's own whatever it is extended to."""
    return schedule(min(step, planned), planned)


#: What one Adam step's program holds beyond the JAX runtime, about: for each pixel slot of the
#: planned (splat, tile) rows, and for each pixel of the working image (the target's maps and the
#: pyramid). Fitted to XLA's own memory analysis of the compiled step (temporary buffers plus
#: arguments) on bob at working sizes 128 to 2,048 and with strands 3 and 6 times wider: the
#: estimate is 5 % to 31 % over it (docs/limits.md).
GRADIENT_BYTES_PER_SLOT = 20
GRADIENT_BYTES_PER_PIXEL = 620
GRADIENT_BYTES_BASE = 8 << 20  # the parameters, Adam's state and the fixed-size buffers


def gradient_bytes(config: RenderConfig) -> int:
    return int(GRADIENT_BYTES_BASE + GRADIENT_BYTES_PER_SLOT * pixel_slots(config)
               + GRADIENT_BYTES_PER_PIXEL * config.width * config.height)


def check_gradient_memory(config: RenderConfig) -> None:
    """Refuse, in one line and before compiling it, a step that would need more than
    :func:`diffhair.render.pipeline.memory_limit` (DIFFHAIR_MAX_GB)."""
    need, limit = gradient_bytes(config), memory_limit()
    if need > limit:
        side = max(config.width, config.height)
        fits = int(side * math.sqrt(limit / need)) // 16 * 16
        raise DiffhairError(
            f"fit: a step at {config.width}x{config.height} working pixels needs about {need / 2**30:.1f} GiB, over "
            f"the {limit / 2**30:.1f} GiB limit (DIFFHAIR_MAX_GB); give a smaller --size (about {fits} would fit) or "
            f"narrower strands, or raise the limit")


class AdamStage:
    """Runs Adam steps of one problem; the state is plain arrays (for checkpoints)."""

    def __init__(self, problem: Problem, config: RenderConfig, p: FitParams, state=None):
        check_gradient_memory(config)
        self.problem, self.config, self.p = problem, config, p
        self._step, adam = _step_fn(config)
        self.state = adam.init(p) if state is None else state
        self.positions = None  # particle positions of the current parameters, once known
        dtype = p.offset.dtype
        self.scales = jax.tree.map(lambda x: jnp.asarray(x, dtype),
                                   FitParams(**{k: STEP_SIZES[k] for k in STEP_SIZES}))

    def retarget(self, config: RenderConfig) -> None:
        """Use larger capacities (after an overflow): one new compile."""
        check_gradient_memory(config)
        self.config = config
        self._step, _ = _step_fn(config)

    def step(self, sched: Schedule, order) -> tuple[float, dict, dict]:
        """One step; returns the loss and its terms before the step, and the render's stats."""
        sharp = Sharpness.of(sched.sharpness)
        self.p, self.state, loss, terms, stats, self.positions = self._step(
            self.p, self.state, self.problem, sharp, order, jnp.asarray(sched.level),
            jnp.asarray(sched.lr, jnp.float32), self.scales)
        return float(loss), {k: float(v) for k, v in terms.items()}, stats

    def hair(self) -> tuple[HairParams, ShadingParams]:
        return _assemble_jit(self.p, self.problem.layout, self.problem.hair0, self.problem.shading0)


_assemble_jit = jax.jit(assemble)  # one program, not twenty compiled op by op


# ----------------------------------------------------------------------------- refinement


class ShadeVars(eqx.Module):
    light: jax.Array
    hair_thresholds: jax.Array
    weight: jax.Array
    log_shininess: jax.Array
    spec_threshold: jax.Array
    skin_threshold: jax.Array  # the skin's last tone boundary (past it: its lightest colour)

    @staticmethod
    def of(shading: ShadingParams) -> "ShadeVars":
        return ShadeVars(shading.light_direction, shading.hair_thresholds, shading.weight,
                         jnp.log(shading.shininess), shading.spec_threshold, shading.skin_thresholds[-1])


class ShadeData(NamedTuple):
    """What the drawing says about the shading, per thing the camera sees (all arrays; a
    weight is the number of working pixels an entry stands for)."""

    normal: jax.Array  # (n, 3) particle normals
    spec_normal: jax.Array  # (m, 3) specular samples' normals and tangents
    spec_tangent: jax.Array
    tone_target: jax.Array  # (n, k) the drawn tone is lit past tone boundary j
    tone_px: jax.Array  # (n,)
    high_target: jax.Array  # (m,) share of the sample's pixels that are drawn highlight
    spec_px: jax.Array  # (m,)
    skin_normal: jax.Array  # (q, 3) head-sphere normals where the drawing shows skin
    skin_lit: jax.Array  # (q,) it shows the lightest skin colour there
    ks: jax.Array
    shininess0: jax.Array  # priors: what the image cannot tell apart stays near these
    weight0: jax.Array
    prior: jax.Array
    # Where highlight strips would be drawn (the geometry is fixed): the samples' pixels and
    # depths, which of them start a new group whatever is marked (a strand's first, or farther
    # than the merge distance from the one before), their strands; the distance to the drawn
    # highlight; where a strip shows (on the hair, not behind it); how many of each strand's
    # samples lie visibly on the drawn highlight.
    spec_uv: jax.Array  # (m, 2)
    spec_z: jax.Array  # (m,)
    spec_breaks: jax.Array  # (m,) bool
    spec_strand: jax.Array  # (m,) int, -1 for padding
    highlight_dt: jax.Array  # (h, w)
    strip_z_max: jax.Array  # (h, w) deepest a strip point may lie and show (-inf off the hair)
    crossing: jax.Array  # (s,)
    max_groups: jax.Array  # the renderer's room for merged points
    left: jax.Array  # (s,) neighbour strands (strips link a strand's points to its right one's), -1 for none
    right: jax.Array


def _share(w):
    return w / jnp.maximum(jnp.sum(w), 1.0)


def _highlight_share(d: ShadeData):
    """Sample weights relative to the drawn highlight's area (at least a tenth of all the
    samples' pixels): dropping a small highlight then costs as much as misplacing a tone
    boundary, where relative to every pixel it would cost next to nothing."""
    area = jnp.maximum(jnp.sum(d.high_target * d.spec_px), 0.1 * jnp.sum(d.spec_px) + 1.0)
    return d.spec_px / area


def _step(x, hard: bool, softness: float):
    return (x > 0).astype(x.dtype) if hard else smoothstep01(x / softness + 0.5)


def shading_residuals(v: ShadeVars, d: ShadeData, hard: bool = False) -> jnp.ndarray:
    """Per seen particle, specular sample and skin pixel: the model's tone, highlight
    membership and skin tone minus the drawing's, weighted by the pixels each stands for; and
    priors that keep what the image cannot tell apart (K_s vs weight vs shininess) near the
    initial values. Memberships are smooth for the solver; ``hard`` gives the renderer's steps,
    which decide between solutions."""
    light = v.light / jnp.sqrt(jnp.sum(v.light**2))
    thr = increasing(v.hair_thresholds)
    lit = _step((d.normal @ light)[:, None] - thr[None, :], hard, 0.1)  # (n, k)
    r_tone = (lit - d.tone_target) * jnp.sqrt(_share(d.tone_px))[:, None]
    spec = specular_term(d.spec_normal, d.spec_tangent, light, ks=d.ks, weight=v.weight,
                         shininess=jnp.exp(v.log_shininess))
    # A sigmoid (not the renderer's compact step): the solver needs a slope far from the threshold too.
    member = (spec > v.spec_threshold).astype(spec.dtype) if hard else jax.nn.sigmoid((spec - v.spec_threshold) / 0.05)
    r_high = (member - d.high_target) * jnp.sqrt(_highlight_share(d))
    skin = _step(d.skin_normal @ light - v.skin_threshold, hard, 0.1)
    r_skin = (skin - d.skin_lit) / jnp.sqrt(jnp.maximum(d.skin_lit.shape[0], 1.0))
    r_prior = d.prior * jnp.stack([v.log_shininess - jnp.log(d.shininess0), v.weight - d.weight0])
    return jnp.concatenate([r_tone.ravel(), r_high, r_skin, r_prior])


def _nearest_sample(layout: HairLayout) -> np.ndarray:
    """Each particle's nearest specular sample on its strand (an index into ``spec_index``;
    -1 where its strand has none), whose highlight strip is drawn over it."""
    spec, spec_strand = np.asarray(layout.spec_index), np.asarray(layout.spec_strand)
    strand = np.asarray(layout.strand)
    out = np.full(layout.n_particles, -1, np.int64)
    valid = np.nonzero(spec_strand >= 0)[0]
    bounds = np.searchsorted(spec_strand[valid], np.arange(layout.n_strands + 1))  # samples are strand-contiguous
    for s_ in np.unique(spec_strand[valid]):
        mine = valid[bounds[s_]:bounds[s_ + 1]]
        parts_of = np.nonzero(strand == s_)[0]
        out[parts_of] = mine[np.abs(parts_of[:, None] - spec[mine][None, :]).argmin(axis=1)]
    return out


def shading_data(layout: HairLayout, hair: HairParams, shading: ShadingParams, camera: Camera,
                 maps: dict, max_groups: int | None = None) -> ShadeData:
    """What the drawing says about each particle, specular sample and skin pixel, from the pixels
    each shows (:func:`particle_footprints`); with ``max_groups``, highlights of more merged
    points than that are ruled out."""
    owner, owner_z = particle_footprints(layout, hair, camera)
    n, m = layout.n_particles, len(layout.spec_index)
    shown = owner >= 0
    who = owner[shown]
    # Tones: each particle's mean drawn cel colour, as "lit past boundary j" of the style's tones.
    on_tone = np.asarray(maps["tone_mask"])[shown] > 0.5
    tone_px = np.bincount(who[on_tone], minlength=n).astype(np.float64)
    drawn = np.asarray(maps["tone"])[shown][on_tone]
    tone = np.stack([np.bincount(who[on_tone], weights=drawn[:, c], minlength=n) for c in range(3)], axis=1)
    tone /= np.maximum(tone_px, 1.0)[:, None]
    colors = np.asarray(shading.hair_colors, np.float64)
    nearest = np.argmin(np.sum((tone[:, None, :] - colors[None]) ** 2, axis=-1), axis=1)
    tone_target = (nearest[:, None] > np.arange(colors.shape[0] - 1)[None, :]).astype(np.float64)
    # Highlight: the share of drawn highlight among the pixels of each sample's particles.
    to_sample = _nearest_sample(layout)[who]
    has = to_sample >= 0
    spec_px = np.bincount(to_sample[has], minlength=m).astype(np.float64)
    high = np.asarray(maps["highlight"][0])[shown][has]
    high_target = np.bincount(to_sample[has], weights=high, minlength=m) / np.maximum(spec_px, 1.0)
    spec_px *= np.asarray(layout.spec_strand) >= 0
    # Skin: head pixels in front of all hair where the drawing shows skin.
    _, head_normal = head_hits(layout, camera)
    on_skin = (owner == HEAD) & (np.asarray(maps["skin_mask"]) > 0.5)
    parts = particles_jit(layout, hair)
    idx = jnp.asarray(layout.spec_index)
    f = parts.normal.dtype
    spec_strand = np.asarray(layout.spec_strand)
    pos = np.asarray(parts.position, np.float64)[np.asarray(layout.spec_index)]
    uv, _, z = discs(camera, pos, np.zeros(len(pos)))
    step = np.linalg.norm(pos - np.roll(pos, 1, axis=0), axis=-1)
    breaks = np.concatenate([[True], spec_strand[1:] != spec_strand[:-1]]) | (step > float(shading.merge_distance))
    drawn_high = np.asarray(maps["highlight"][0]) > 0.5
    highlight_dt = ndimage.distance_transform_edt(~drawn_high) if drawn_high.any() else np.full(owner.shape, 1e3)
    x, y = _pixel(uv, owner.shape)
    hair_z = np.where(shown, owner_z, -np.inf)  # strips are drawn on hair only, and not behind it
    seen = z <= hair_z[y, x] + STRIP_DEPTH_TOLERANCE * float(layout.head_radius)
    near = (highlight_dt[y, x] <= STRIP_NEAR_PX) & (spec_strand >= 0) & seen
    crossing = np.bincount(spec_strand[near], minlength=layout.n_strands).astype(np.float64)
    return ShadeData(
        parts.normal, parts.normal[idx], parts.tangent[idx], jnp.asarray(tone_target, f), jnp.asarray(tone_px, f),
        jnp.asarray(high_target, f), jnp.asarray(spec_px, f), jnp.asarray(head_normal[on_skin], f),
        jnp.asarray(np.asarray(maps["skin_lit"])[on_skin] > 0.5, f), jnp.asarray(shading.ks, f), jnp.asarray(shading.shininess, f),
        jnp.asarray(shading.weight, f), jnp.asarray(0.05, f), jnp.asarray(uv, f), jnp.asarray(z, f),
        jnp.asarray(breaks), jnp.asarray(spec_strand), jnp.asarray(highlight_dt, f),
        jnp.asarray(hair_z + STRIP_DEPTH_TOLERANCE * float(layout.head_radius), f), jnp.asarray(crossing, f),
        jnp.asarray(m if max_groups is None else max_groups), jnp.asarray(layout.left), jnp.asarray(layout.right))


def _pixel(uv, shape):
    h, w = shape
    x = np.clip(np.floor(uv[:, 0]).astype(np.int64), 0, w - 1)
    y = np.clip(np.floor(uv[:, 1]).astype(np.int64), 0, h - 1)
    return x, y


#: Strips show where they lie at most this deep (head radii) behind the hair in front (as in
#: ``render_layers``).
STRIP_DEPTH_TOLERANCE = 0.25
#: A strip point this near the drawn highlight (working pixels) is on it.
STRIP_NEAR_PX = 2.0
#: Beyond this distance from the drawn highlight a strip point is as wrong as it gets.
STRIP_FAR_PX = 16.0


def _strip_terms(marked, d: ShadeData):
    m = marked.shape[0]
    marked = marked & (d.spec_strand >= 0)
    start = marked & (d.spec_breaks | ~jnp.roll(marked, 1).at[0].set(False))
    # Each run of marked samples is one group (a merged point). The unmarked samples join the
    # run before them, adding nothing, so the group ids are sorted: the search evaluates this
    # 34,000 times a call, and sorted ids and one sum for count, pixel and depth take a quarter
    # off its time, with the same results.
    seg = jnp.maximum(jnp.cumsum(start) - 1, 0)
    values = jnp.concatenate([jnp.ones_like(d.spec_z)[:, None], d.spec_uv, d.spec_z[:, None]], axis=1)
    sums = jax.ops.segment_sum(jnp.where(marked[:, None], values, 0.0), seg, m, indices_are_sorted=True)
    count = sums[:, 0]
    uv, z = sums[:, 1:3] / jnp.maximum(count, 1.0)[:, None], sums[:, 3] / jnp.maximum(count, 1.0)
    h, w = d.highlight_dt.shape
    x = jnp.clip(jnp.floor(uv[:, 0]).astype(jnp.int32), 0, w - 1)
    y = jnp.clip(jnp.floor(uv[:, 1]).astype(jnp.int32), 0, h - 1)
    on = (count > 0) & (z <= d.strip_z_max[y, x])
    dist = jnp.minimum(d.highlight_dt[y, x], STRIP_FAR_PX) / STRIP_FAR_PX
    far = jnp.sum(on * dist) / jnp.maximum(jnp.sum(on), 1.0)
    strand = jax.ops.segment_max(jnp.where(marked, d.spec_strand, -1), seg, m, indices_are_sorted=True)
    hit = on & (d.highlight_dt[y, x] <= STRIP_NEAR_PX)
    s = d.crossing.shape[0]
    covered = jnp.zeros(s + 1, d.spec_uv.dtype).at[jnp.where(hit, strand, s)].max(1.0)
    # A point with no neighbour's point to link to is not drawn: only strips are.
    covered = covered[:s] * jnp.maximum(covered[jnp.where(d.left >= 0, d.left, s)],
                                        covered[jnp.where(d.right >= 0, d.right, s)])
    miss = jnp.sum(d.crossing * (1.0 - covered)) / jnp.maximum(jnp.sum(d.crossing), 1e-9)
    return far, miss, jnp.sum(count > 0), jnp.sum(on)


def strip_cost(marked, d: ShadeData):
    """How far the highlight strips of the marked samples lie from the drawn highlight: the
    paper merges each run of marked samples along a strand into one point and draws strips
    between those points (``diffhair.render.highlight``), so it is the merged points that must
    land on the drawing's highlight, not every marked sample. Two parts, each in [0, 1]: the mean
    distance of the points on the hair from the drawn highlight (capped), and the share of the
    drawn highlight's strands that have no point on it beside a neighbour strand's point (to
    link a strip to). No highlight at all costs 1."""
    far, miss, groups, on = _strip_terms(marked, d)
    cost = jnp.where(jnp.sum(d.crossing) > 0, far + miss, on / jnp.maximum(groups, 1.0))
    # More groups than the renderer has room for would make the fit plan again (a recompile).
    return jnp.where(groups > d.max_groups, jnp.inf, cost)


@jax.jit
def touches_drawn_highlight(v: ShadeVars, d: ShadeData):
    """Whether a strip of this shading lies on the drawn highlight (then the fit's own gradients
    can move it; a search is only needed where none does)."""
    light = v.light / jnp.linalg.norm(v.light)
    marked = _spec(light, jnp.clip(v.weight, 0.0, 1.0), jnp.exp(v.log_shininess), d) > v.spec_threshold
    return _strip_terms(marked, d)[1] < 1.0


#: The search before Levenberg-Marquardt: light directions on a grid of elevations and
#: azimuths (degrees) about the direction towards the camera, every one of them; weights; and
#: thresholds (in units of K_s for the highlight, of N.L over [-1, 1] for tone boundaries).
SEARCH_ELEVATIONS = np.linspace(-84.0, 84.0, 15)
SEARCH_AZIMUTHS = np.linspace(-180.0, 156.0, 15)
SEARCH_WEIGHTS = np.linspace(0.0, 1.0, 6)
SEARCH_THRESHOLDS = np.linspace(0.02, 0.98, 25)


def search_lights(camera: Camera, around: np.ndarray | None = None) -> np.ndarray:
    """The search's light directions (unit vectors, world space): the whole sphere, or with
    ``around`` (a direction) a grid of the same size a grid step either side of it."""
    back, up, right = (np.asarray(a, np.float64) for a in (-camera.rotation[2], -camera.rotation[1], camera.rotation[0]))
    els, azs = np.radians(SEARCH_ELEVATIONS), np.radians(SEARCH_AZIMUTHS)
    if around is not None:
        a = np.asarray(around, np.float64) / np.linalg.norm(around)
        el0, az0 = np.arcsin(np.clip(a @ up, -1, 1)), np.arctan2(a @ right, a @ back)
        els = el0 + (els - els.mean()) / (els.max() - els.min()) * 2 * (els[1] - els[0])
        azs = az0 + (azs - azs.mean()) / (azs.max() - azs.min()) * 2 * (azs[1] - azs[0])
    el, az = np.meshgrid(els, azs, indexing="ij")
    d = (np.cos(el) * np.cos(az))[..., None] * back + (np.cos(el) * np.sin(az))[..., None] * right \
        + np.sin(el)[..., None] * up
    return d.reshape(-1, 3)


def _tone_errors(light, d: ShadeData, thr, skin_thr):
    """Hard errors of the hair's tone boundaries (T, k) and of the skin's (S,), for candidate
    thresholds ``thr`` (T,) and ``skin_thr`` (S,)."""
    lit = (d.normal @ light)[:, None, None] > thr[None, :, None]
    err_t = jnp.sum((lit - d.tone_target[:, None, :]) ** 2 * _share(d.tone_px)[:, None, None], axis=0)
    skin = (d.skin_normal @ light)[:, None] > skin_thr[None, :]
    err_s = jnp.mean((skin - d.skin_lit[:, None]) ** 2, axis=0) if d.skin_lit.shape[0] else jnp.zeros_like(skin_thr)
    return err_t, err_s


def _spec(light, weight, shininess, d: ShadeData):
    return specular_term(d.spec_normal, d.spec_tangent, light, ks=d.ks, weight=weight, shininess=shininess)


@jax.jit
def shading_cost(v: ShadeVars, d: ShadeData):
    """What decides between shadings: the hard tone and skin errors plus :func:`strip_cost`."""
    light = v.light / jnp.linalg.norm(v.light)
    err_t, err_s = _tone_errors(light, d, increasing(v.hair_thresholds), v.skin_threshold[None])
    marked = _spec(light, jnp.clip(v.weight, 0.0, 1.0), jnp.exp(v.log_shininess), d) > v.spec_threshold
    return jnp.trace(err_t) + err_s[0] + strip_cost(marked, d)


@jax.jit
def _search(lights, d: ShadeData):
    """For every light: the best tone boundaries, weight and highlight threshold and the
    :func:`shading_cost` they give (shininess as it is): given the light each is a
    one-dimensional choice, so a grid finds it."""
    thr = jnp.asarray(SEARCH_THRESHOLDS, d.normal.dtype)
    weights = jnp.asarray(SEARCH_WEIGHTS, d.normal.dtype)

    def one(light):
        err_t, err_s = _tone_errors(light, d, 2.0 * thr - 1.0, 2.0 * thr - 1.0)

        def for_weight(w):
            spec = _spec(light, w, d.shininess0, d)
            return jax.vmap(lambda t: strip_cost(spec > t * d.ks, d))(thr)

        cost = jax.vmap(for_weight)(weights)  # (W, T)
        j = jnp.argmin(cost)
        jw, jt = j // thr.shape[0], j % thr.shape[0]
        return (jnp.sum(jnp.min(err_t, axis=0)) + jnp.min(err_s) + cost[jw, jt],
                2.0 * thr[jnp.argmin(err_t, axis=0)] - 1.0, weights[jw], thr[jt] * d.ks, 2.0 * thr[jnp.argmin(err_s)] - 1.0)

    return jax.lax.map(one, lights)


def search_shading(layout: HairLayout, hair: HairParams, shading: ShadingParams, camera: Camera,
                   maps: dict, data: ShadeData | None = None, max_groups: int | None = None,
                   only_if_apart: bool = False) -> ShadeVars:
    """The best light, tone boundaries, weight and thresholds for this geometry by
    :func:`_search`: over the whole sphere of light directions, then a finer grid about the best
    (of the same size: no second compile); the shading as it is where that is no better, or
    (``only_if_apart``) where its highlight already touches the drawn one. Needed because a
    highlight that does not overlap the drawn one has no gradient towards it: the fit runs it
    before Adam (only if apart), and :func:`shading_candidates` again after."""
    d = shading_data(layout, hair, shading, camera, maps, max_groups) if data is None else data
    now = _best_skin_threshold(ShadeVars.of(shading), d)
    if only_if_apart and bool(touches_drawn_highlight(now, d)):
        return now
    lights = jnp.asarray(search_lights(camera), d.normal.dtype)
    cost = _search(lights, d)[0]
    lights = jnp.asarray(search_lights(camera, np.asarray(lights[int(jnp.argmin(cost))])), d.normal.dtype)
    cost, tone_thr, w, t, skin_thr = _search(lights, d)
    best = int(jnp.argmin(cost))
    found = ShadeVars(lights[best], increasing(tone_thr[best]), w[best], jnp.log(shading.shininess), t[best],
                      skin_thr[best])
    return found if float(shading_cost(found, d)) < float(shading_cost(now, d)) else now


@jax.jit
def _best_skin_threshold(v: ShadeVars, d: ShadeData) -> ShadeVars:
    """``v`` with the skin boundary that fits its light best (a one-dimensional choice)."""
    thr = 2.0 * jnp.asarray(SEARCH_THRESHOLDS, d.normal.dtype) - 1.0
    _, err_s = _tone_errors(v.light / jnp.linalg.norm(v.light), d, thr[:1], thr)
    return eqx.tree_at(lambda x: x.skin_threshold, v, thr[jnp.argmin(err_s)])


@jax.jit
def tone_cost(v: ShadeVars, d: ShadeData):
    """The hard errors of the tone boundaries and of the skin's: :func:`shading_cost` less its
    highlight part."""
    err_t, err_s = _tone_errors(v.light / jnp.linalg.norm(v.light), d, increasing(v.hair_thresholds),
                                v.skin_threshold[None])
    return jnp.trace(err_t) + err_s[0]


class ShadingCandidate(NamedTuple):
    label: str  # where it came from: "fitted" or "searched", "+LM" once refined
    shading: ShadingParams
    cost: float  # shading_cost
    tone_cost: float
    steps: int  # Levenberg-Marquardt's


def shading_candidates(layout: HairLayout, hair: HairParams, shading: ShadingParams, camera: Camera,
                       maps: dict, max_steps: int = 20) -> list[ShadingCandidate]:
    """Levenberg-Marquardt (optimistix) on :func:`shading_residuals` from the fitted shading and
    from :func:`search_shading`'s best: the two starts and their solutions (each with the skin
    boundary that suits its light), least :func:`shading_cost` first, those no different from an
    earlier one left out."""
    d = shading_data(layout, hair, shading, camera, maps)
    starts = {"fitted": ShadeVars.of(shading), "searched": search_shading(layout, hair, shading, camera, maps, d)}
    found: list[tuple[str, ShadeVars, int]] = []
    for name, start in starts.items():
        v, n_steps = _solve(start, d, max_steps)
        for label, x, n in ((name, start, 0), (name + "+LM", v, int(n_steps))):
            x = _best_skin_threshold(x, d)
            if not any(_same(x, y) for _, y, _ in found):
                found.append((label, x, n))
    out = [ShadingCandidate(label, _shading_of(shading, x), float(shading_cost(x, d)), float(tone_cost(x, d)), n)
           for label, x, n in found]
    return sorted((c for c in out if np.isfinite(c.cost)), key=lambda c: c.cost) or out[:1]


def _same(a: ShadeVars, b: ShadeVars) -> bool:
    return all(np.allclose(np.asarray(x), np.asarray(y), rtol=1e-6, atol=1e-7)
               for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)))


def _shading_of(shading: ShadingParams, v: ShadeVars) -> ShadingParams:
    """``shading`` with the values of ``v`` (the skin's boundaries moved together, gaps kept)."""
    skin = shading.skin_thresholds + (v.skin_threshold - shading.skin_thresholds[-1])
    return eqx.tree_at(lambda s: (s.light_direction, s.hair_thresholds, s.weight, s.shininess, s.spec_threshold,
                                  s.skin_thresholds),
                       shading, (v.light / jnp.linalg.norm(v.light), increasing(v.hair_thresholds),
                                 jnp.clip(v.weight, 0.0, 1.0), jnp.exp(v.log_shininess), v.spec_threshold, skin))


def refine_shading(layout: HairLayout, hair: HairParams, shading: ShadingParams, camera: Camera,
                   maps: dict, max_steps: int = 20) -> tuple[ShadingParams, dict]:
    """Of :func:`shading_candidates`, the one with the least :func:`shading_cost` (the fit
    chooses among them by their renders instead: ``fit/refine.py``), and what was done."""
    cands = shading_candidates(layout, hair, shading, camera, maps, max_steps)
    before = next((c.cost for c in cands if c.label == "fitted"), math.inf)
    best = cands[0]
    return best.shading, {"cost_before": before, "cost_after": best.cost, "kept": best.label, "steps": best.steps}


@functools.partial(jax.jit, static_argnums=2)
def _solve(v0, d, max_steps):
    solver = optx.LevenbergMarquardt(rtol=1e-5, atol=1e-7)
    sol = optx.least_squares(shading_residuals, solver, v0, args=d, max_steps=max_steps, throw=False)
    return sol.value, sol.stats["num_steps"]
