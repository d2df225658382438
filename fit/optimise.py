"""The two optimisation stages (SPEC 3).

* :class:`AdamStage`: coarse to fine with optax's Adam on every fitted parameter. The target
  walks down its Gaussian pyramid while the renderer sharpens, all inside one compiled step
  (levels and sharpness are arrays), so a whole fit compiles its step once.
* :func:`refine_shading` (optimistix, Levenberg-Marquardt): with the geometry fixed, the light
  direction, tone thresholds and highlight parameters are refined on a reduced residual, one
  entry per visible particle and specular sample, no image: does each specular sample's soft
  membership match the drawing's highlight where it lands, and does each particle's tone match
  the drawing's tone there. A handful of parameters by a few thousand residuals gives an exact
  Jacobian by forward mode, where a dense Jacobian of every pixel by every parameter would not fit.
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
import optimistix as optx

from diffhair.camera import Camera
from diffhair.model import HairLayout, HairParams, ShadingParams, particles
from diffhair.render.pipeline import RenderConfig, Sharpness, render_layers
from diffhair.render.shade import smoothstep01, soft_membership, specular_term

from . import losses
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


class AdamStage:
    """Runs Adam steps of one problem; the state is plain arrays (for checkpoints)."""

    def __init__(self, problem: Problem, config: RenderConfig, p: FitParams, state=None):
        self.problem, self.config, self.p = problem, config, p
        self._step, adam = _step_fn(config)
        self.state = adam.init(p) if state is None else state
        self.positions = None  # particle positions of the current parameters, once known
        dtype = p.offset.dtype
        self.scales = jax.tree.map(lambda x: jnp.asarray(x, dtype),
                                   FitParams(**{k: STEP_SIZES[k] for k in STEP_SIZES}))

    def retarget(self, config: RenderConfig) -> None:
        """Use larger capacities (after an overflow): one new compile."""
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
        return assemble(self.p, self.problem.layout, self.problem.hair0, self.problem.shading0)


# ----------------------------------------------------------------------------- refinement


class ShadeVars(eqx.Module):
    light: jax.Array
    hair_thresholds: jax.Array
    weight: jax.Array
    log_shininess: jax.Array
    spec_threshold: jax.Array


def _sample(image: jnp.ndarray, uv: jnp.ndarray) -> jnp.ndarray:
    h, w = image.shape[:2]
    x = jnp.clip(jnp.floor(uv[:, 0]).astype(jnp.int32), 0, w - 1)
    y = jnp.clip(jnp.floor(uv[:, 1]).astype(jnp.int32), 0, h - 1)
    return image[y, x]


def shading_residuals(v: ShadeVars, args) -> jnp.ndarray:
    """Per visible particle and specular sample: model tone and highlight membership minus the
    drawing's, plus priors that keep what the image cannot tell apart (K_s vs weight vs
    shininess) near the initial values."""
    layout, parts, shading0, tone_target, tone_seen, high_target, spec_seen, prior = args
    light = v.light / jnp.sqrt(jnp.sum(v.light**2))
    thr = increasing(v.hair_thresholds)
    ndotl = parts.normal @ light
    lit = smoothstep01((ndotl[:, None] - thr[None, :]) / 0.1 + 0.5)  # (n, k)
    r_tone = (lit - tone_target) * tone_seen[:, None]
    idx = jnp.asarray(layout.spec_index)
    spec = specular_term(parts.normal[idx], parts.tangent[idx], light, ks=shading0.ks, weight=v.weight,
                         shininess=jnp.exp(v.log_shininess))
    member = soft_membership(spec, v.spec_threshold, 0.05)
    r_high = (member - high_target) * spec_seen
    r_prior = jnp.stack([prior * (v.log_shininess - jnp.log(shading0.shininess)),
                         prior * (v.weight - shading0.weight)])
    n_t, n_h = jnp.maximum(jnp.sum(tone_seen), 1.0), jnp.maximum(jnp.sum(spec_seen), 1.0)
    return jnp.concatenate([r_tone.ravel() / jnp.sqrt(n_t), r_high / jnp.sqrt(n_h), r_prior])


def visible_particles(layout: HairLayout, hair: HairParams, camera: Camera) -> np.ndarray:
    """Which particles the camera sees (host numpy): nearest in a z-buffer of the billboard
    discs, and not behind the head sphere."""
    parts = _particles_jit(layout, hair)
    uv, z = (np.asarray(a, np.float64) for a in camera.project(parts.position))
    r = np.maximum(0.5 * np.asarray(parts.width) * np.asarray(camera.pixel_scale(jnp.asarray(z))), 0.5)
    w, h = camera.width, camera.height
    zbuf = np.full((h, w), np.inf)
    for i in np.argsort(z):
        x0, x1 = max(int(uv[i, 0] - r[i]), 0), min(int(uv[i, 0] + r[i]) + 1, w)
        y0, y1 = max(int(uv[i, 1] - r[i]), 0), min(int(uv[i, 1] + r[i]) + 1, h)
        if x0 < x1 and y0 < y1:
            zbuf[y0:y1, x0:x1] = np.minimum(zbuf[y0:y1, x0:x1], z[i])
    x = np.clip(uv[:, 0].astype(int), 0, w - 1)
    y = np.clip(uv[:, 1].astype(int), 0, h - 1)
    tol = 0.15 * float(layout.head_radius)
    near = z <= zbuf[y, x] + tol
    # Behind the head: the segment from the eye to the particle passes through the sphere.
    eye = np.asarray(camera.eye, np.float64)
    c = np.asarray(layout.head_center, np.float64)
    pos = np.asarray(parts.position, np.float64)
    d = pos - eye
    t = np.clip(np.sum((c - eye) * d, axis=1) / np.maximum(np.sum(d * d, axis=1), 1e-12), 0.0, 1.0)
    closest = np.linalg.norm(eye + t[:, None] * d - c, axis=1)
    hidden = (closest < float(layout.head_radius) * 0.98) & (t < 0.999)
    in_frame = (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h) & (z > 0)
    return near & ~hidden & in_frame


def refine_shading(layout: HairLayout, hair: HairParams, shading: ShadingParams, camera: Camera,
                   maps: dict, max_steps: int = 20) -> tuple[ShadingParams, dict]:
    """Levenberg-Marquardt (optimistix) on :func:`shading_residuals`, for the particles the
    camera sees, with the drawing's values where each lands."""
    parts = _particles_jit(layout, hair)
    uv, z = camera.project(parts.position)
    seen = jnp.asarray(visible_particles(layout, hair, camera))
    # The drawing's tone at each particle, as "lit past threshold k" indicators.
    colors = shading.hair_colors
    tone = _sample(jnp.asarray(maps["tone"]), uv)
    nearest = jnp.argmin(jnp.sum((tone[:, None, :] - colors[None]) ** 2, axis=-1), axis=1)
    k = shading.hair_thresholds.shape[0]
    tone_target = (nearest[:, None] > jnp.arange(k)[None, :]).astype(uv.dtype)
    tone_seen = (seen & (_sample(jnp.asarray(maps["tone_mask"]), uv) > 0.5)).astype(uv.dtype)
    idx = jnp.asarray(layout.spec_index)
    valid = jnp.asarray(layout.spec_strand) >= 0
    high_target = _sample(jnp.asarray(maps["highlight"][0]), uv[idx])
    spec_seen = (seen[idx] & valid).astype(uv.dtype)
    v0 = ShadeVars(shading.light_direction, shading.hair_thresholds, shading.weight,
                   jnp.log(shading.shininess), shading.spec_threshold)
    args = (layout, parts, shading, tone_target, tone_seen, high_target, spec_seen, jnp.asarray(0.05, uv.dtype))
    before = float(_cost(v0, args))
    v, n_steps = _solve(v0, args, max_steps)
    after = float(_cost(v, args))
    if not np.isfinite(after) or after > before:  # keep the better of the two
        v, after = v0, before
    light = v.light / jnp.linalg.norm(v.light)
    out = eqx.tree_at(lambda s: (s.light_direction, s.hair_thresholds, s.weight, s.shininess, s.spec_threshold),
                      shading, (light, increasing(v.hair_thresholds), jnp.clip(v.weight, 0.0, 1.0),
                                jnp.exp(v.log_shininess), v.spec_threshold))
    return out, {"residual_before": before, "residual_after": after, "steps": int(n_steps)}


_particles_jit = jax.jit(particles)


@jax.jit
def _cost(v, args):
    return jnp.sum(shading_residuals(v, args) ** 2)


@functools.partial(jax.jit, static_argnums=2)
def _solve(v0, args, max_steps):
    solver = optx.LevenbergMarquardt(rtol=1e-5, atol=1e-7)
    sol = optx.least_squares(shading_residuals, solver, v0, args=args, max_steps=max_steps, throw=False)
    return sol.value, sol.stats["num_steps"]
