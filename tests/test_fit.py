"""Fitting (SPEC 3): target preparation against ground truth, metrics, each loss term, recovery of
a known style, the example drawings scored against their SVG masks, 3D plausibility, resume."""

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from PIL import Image

from diffhair.camera import default_head_box, head_camera
from diffhair.fit import FitOptions, fit, load_drawing, prepare_target
from diffhair.fit import footprints, losses, optimise, refine, run, trim
from diffhair.fit.metrics import chamfer, iou, silhouette_chamfer
from diffhair.fit.optimise import TERMS, AdamStage, schedule
from diffhair.fit.candidate import Candidate, plan_config, standard_sizes
from diffhair.io import save_png
from diffhair.model import HairParams, build, pad_model, particles_jit, segment_ends
from diffhair.order import draw_order
from diffhair.render import Renderer, Sharpness
from diffhair.spline import dense_curve
from diffhair.style import load_style
from diffhair.templates import TEMPLATES, template

ROOT = Path(__file__).resolve().parents[1]
DRAWINGS = ROOT / "docs" / "drawings"
#: Head boxes of the example drawings (from their SVG sources) and their files.
EXAMPLES = {"bob": ("bob.png", (151, 145, 361, 355)), "long": ("long.png", (161, 120, 351, 310)),
            "swept": ("swept.jpg", (150, 140, 330, 320))}


def _mask(path: Path) -> np.ndarray:
    with Image.open(path) as im:
        return np.asarray(im.convert("L")) > 127


def _centroid(m: np.ndarray) -> np.ndarray:
    y, x = np.nonzero(m)
    return np.array([x.mean(), y.mean()])


# ----------------------------------------------------------------------------- target and metrics


@pytest.mark.parametrize("name", list(EXAMPLES))
def test_target_classes_match_the_svg_ground_truth(name):
    file, box = EXAMPLES[name]
    hair, high = _mask(DRAWINGS / f"{name}.hair.png"), _mask(DRAWINGS / f"{name}.highlight.png")
    t = prepare_target(load_drawing(DRAWINGS / file), "color", box)
    assert iou(t.hair, hair) > 0.96
    # No specks: swept.jpg's JPEG ringing along the chin line once made hair specks there
    # (target-to-truth chamfer 2.8 px), which the fit then grew strand tips into.
    assert silhouette_chamfer(t.hair, hair) < 1.0
    assert iou(t.highlight, high) > 0.75
    assert len(t.palette["hair"]) >= 1 and len(t.palette["line"]) == 1
    lines = prepare_target(load_drawing(DRAWINGS / f"{name}.lines.png"), "lines", box)
    assert iou(lines.hair, hair) > 0.97 and silhouette_chamfer(lines.hair, hair) < 1.0
    assert not lines.highlight.any()
    w, h = t.work_size
    assert max(w, h) == 256 and t.maps["hair"].shape == (3, h, w)


def test_the_hair_s_tone_targets_are_hair_colours():
    """Generated tuning drawing 44: black hair shaded in thin dark bands, which count as ink, so
    the colours filled in there came from the background and the face round it (59 % of the
    plain hair's tone targets, and the fitted lit tone went grey). Every tone target of the hair
    must be one of its palette's hair colours."""
    from diffhair.fit.drawings import generate

    d = generate(44, 512, "color")
    t = prepare_target(d.rgb, "color", d.face_box, hair=d.hair)
    mask = t.maps["tone_mask"] > 0.5
    hair = np.asarray(t.palette["hair"])
    off = np.min(np.linalg.norm(t.maps["tone"][mask][:, None] - hair[None], axis=-1), axis=1)
    assert mask.sum() > 1000 and np.all(off < 1e-6)


def test_metrics_on_known_shapes():
    a = np.zeros((40, 40), bool)
    a[10:20, 10:20] = True
    b = np.roll(a, 3, axis=1)
    assert iou(a, a) == 1.0 and iou(a, b) == pytest.approx(70 / 130)
    assert chamfer(a, a) == 0.0
    # Boundaries of two squares 3 px apart: the vertical sides are 3 px off, the others overlap
    # or run parallel, so the mean is between 0 and 3.
    assert 0.5 < silhouette_chamfer(a, b) < 3.0
    assert chamfer(a, np.zeros_like(a)) == float("inf")


# ----------------------------------------------------------------------------- the loss terms


@pytest.fixture(scope="module")
def bob_problem():
    file, box = EXAMPLES["bob"]
    target = prepare_target(load_drawing(DRAWINGS / file), "color", box)
    cand = Candidate("bob", template("bob"), target, standard_sizes([]), FitOptions())
    return target, cand, plan_config([cand], target)


@pytest.mark.slow
def test_each_loss_term_goes_down_on_its_own(bob_problem):
    target, cand, config = bob_problem
    rng = np.random.default_rng(3)
    shaken = cand.p0
    offset = jnp.asarray(0.05 * rng.standard_normal(shaken.offset.shape), shaken.offset.dtype)
    for term in TERMS:
        weights = {k: jnp.asarray(1.0 if k == term else 0.0, jnp.float32) for k in TERMS}
        problem = cand.problem._replace(weights=weights)
        start = type(shaken)(**{**vars(shaken), "offset": offset})
        stage = AdamStage(problem, config, start)
        values = []
        for i in range(6):
            loss, terms, _ = stage.step(schedule(60, 100), _order(cand, stage))
            values.append(loss)
        assert values[-1] < values[0], (term, values)


def _order(cand, stage):
    cand.stage = stage
    return cand.order()


# ----------------------------------------------------------------------------- recovery


def _render_truth(style, size, tmp_path):
    layout, hair, shading = build(style)
    camera = head_camera(size, size, head_center=style.head_center, head_radius=style.head_radius)
    layers = Renderer(layout, size, size)(hair, shading, camera, Sharpness.hard())
    return layout, hair, camera, layers


def _perturbed(style, seed=1):
    rng = np.random.default_rng(seed)
    strands = []
    for s in style.strands:
        p = np.asarray(s.points)
        bend = rng.normal(0.0, 0.06, 3) * np.linspace(0.0, 1.0, len(p))[:, None]  # roots stay put
        strands.append(dataclasses.replace(s, points=p + bend, width=s.width * 1.15))
    sp = style.shading.specular
    spec = dataclasses.replace(sp, weight=sp.weight * 0.8, threshold=sp.threshold + 0.05)
    return style.replace(strands=strands, shading=dataclasses.replace(style.shading, specular=spec))


def _screen_error(layout, hair_a, hair_b, camera) -> float:
    uv_a, _ = camera.project(particles_jit(layout, hair_a).position)
    uv_b, _ = camera.project(particles_jit(layout, hair_b).position)
    return float(jnp.median(jnp.linalg.norm(uv_a - uv_b, axis=-1)))


@pytest.mark.slow
def test_recovers_a_rendered_style_in_color_mode(tmp_path):
    """The fitting alone, as ``diffhair eval --given truth`` measures it: the true hair mask is
    given (``--hair-mask``), so the segmentation's own error on this drawing (hair IoU 0.984)
    does not decide the outcome, and so is the box the truth was rendered in (the default
    framing; a face drawn without features is found in the render, a little smaller); the
    colours still come from the drawing.

    The bars are what plausible fits reach over perturbations (docs/fitting.md, "Kinks
    unbent"): perturbation seeds 1, 2 and 3 came back at hair IoU 0.969, 0.979 and 0.970 with a
    particle error of 0.64, 0.70 and 0.84 of the start's. They were 0.97 and 0.75, which fits
    met only with fringe locks folded (to 3.9 rad of turning, where bob's turn 1.15 and its most
    curved strand 1.7) and, even so, only on some machines' rounding."""
    truth = template("bob")
    layout, hair, camera, layers = _render_truth(truth, 512, tmp_path)
    a = np.asarray(layers.composite)[..., 3:]
    drawing = np.asarray(layers.composite)[..., :3] * a + (1 - a) * np.array([0.85, 0.9, 0.95])
    save_png(tmp_path / "truth.png", drawing)
    want_hair = np.asarray(layers.coverage) > 0.5
    Image.fromarray((want_hair * 255).astype(np.uint8)).save(tmp_path / "mask.png")
    start = _perturbed(truth)
    _, hair_start, _ = build(start)
    result = fit(tmp_path / "truth.png", tmp_path / "out",
                 FitOptions(init=start, steps=250, hair_mask=str(tmp_path / "mask.png"),
                            head_box=default_head_box(512, 512)), progress=False)
    got = result.layers
    assert result.report["segmentation"]["source"].startswith("mask ")  # the mask given was used
    assert iou(np.asarray(got.coverage) > 0.5, want_hair) >= 0.96
    _, fitted, _ = build(result.style, settle=False)
    turning = lambda h: losses.plausibility(np.asarray(h.points), layout.counts, truth.head_center,  # noqa: E731
                                            truth.head_radius)["turning"]
    assert turning(fitted).max() <= turning(hair_start).max() + losses.TURN_SLACK  # no kink
    before = _screen_error(layout, hair_start, hair, camera)
    after = _screen_error(layout, fitted, hair, camera)
    # Partly recovered (the rest moves particles along their strands or in depth, which the
    # silhouette barely shows).
    assert after < 0.9 * before and after < 3.0, (before, after)
    hi_true, hi_got = np.asarray(layers.highlight) > 0.5, np.asarray(got.highlight) > 0.5
    # The highlight lands where the truth's is: centres within 10 px (the head is 205 px wide).
    assert hi_got.any() and np.linalg.norm(_centroid(hi_got) - _centroid(hi_true)) < 10.0
    assert iou(hi_got, hi_true) > 0.25


@pytest.mark.slow
def test_recovers_the_shape_from_line_art(tmp_path):
    truth = template("bob")
    layout, hair, camera, layers = _render_truth(truth, 512, tmp_path)
    save_png(tmp_path / "lines.png", 1.0 - np.asarray(layers.outline))
    start = _perturbed(truth, seed=2)
    result = fit(tmp_path / "lines.png", tmp_path / "out", FitOptions(init=start, steps=100, mode="lines"),
                 progress=False)
    assert iou(np.asarray(result.layers.coverage) > 0.5, np.asarray(layers.coverage) > 0.5) >= 0.95
    assert result.report["outline_chamfer_px"] < 3.0


# ----------------------------------------------------------------------------- the shading search


def _drawn(style, size):
    """A style rendered hard at ``size`` and prepared as a colour-mode target."""
    layout, hair, shading = build(style)
    camera = head_camera(size, size, head_center=style.head_center, head_radius=style.head_radius)
    layers = Renderer(layout, size, size)(hair, shading, camera, Sharpness.hard())
    a = np.asarray(layers.composite)[..., 3:]
    rgb = np.asarray(layers.composite)[..., :3] * a + (1 - a) * np.array([0.85, 0.9, 0.95])
    target = prepare_target(rgb, "color", size=size)
    return layout, hair, shading, camera, layers, {k: jnp.asarray(v) for k, v in target.maps.items()}


def test_particle_footprints_show_what_the_renderer_shows():
    layout, hair, shading, camera, layers, _ = _drawn(template("long"), 128)
    owner, depth = footprints.particle_footprints(layout, hair, camera)
    hair_px = np.asarray(layers.coverage) > 0.5
    assert iou(owner >= 0, hair_px) > 0.93
    both = (owner >= 0) & hair_px
    # The particle painted on top is the one the renderer shows: their depths agree.
    assert np.median(np.abs(depth[both] - np.asarray(layers.depth)[both])) < 0.02
    head = owner == footprints.HEAD
    assert head.any() and not (head & hair_px).mean() > 0.02


@pytest.mark.parametrize("chunk", [footprints.PAIRS_PER_CHUNK, 300])
def test_particle_footprints_are_the_splats_painted_one_by_one_in_drawing_order(monkeypatch, chunk):
    """The vectorised painting against the slow reference: every splat painted alone, in the
    renderer's drawing order, over the whole image; also with chunks of a few splats each."""
    monkeypatch.setattr(footprints, "PAIRS_PER_CHUNK", chunk)
    style = template("spiky")
    layout, hair, _ = build(style)
    camera = head_camera(96, 96, head_center=style.head_center, head_radius=style.head_radius, yaw_deg=35.0)
    owner, depth = footprints.particle_footprints(layout, hair, camera)
    parts = particles_jit(layout, hair)
    uv, r, z = footprints.discs(camera, parts.position, parts.width)
    nxt = np.asarray(segment_ends(layout))
    order = draw_order(layout, np.asarray(parts.position, np.float64), np.asarray(camera.eye, np.float64))
    want, want_z = np.full((96, 96), -1), np.full((96, 96), np.inf)
    xs = ys = np.arange(96) + 0.5
    for i in order:
        if z[i] > 0 and z[nxt[i]] > 0 and layout.size[layout.strand[i]] > 0:
            inside = footprints.segment_mask(xs, ys, uv[i:i + 1], uv[nxt[i]:nxt[i] + 1] - uv[i:i + 1], r[i:i + 1],
                                             r[nxt[i]:nxt[i] + 1] - r[i:i + 1])[0]
            want[inside], want_z[inside] = i, z[i]
    head_z, _ = footprints.head_hits(layout, camera)
    front = head_z < want_z
    want[front] = footprints.HEAD
    assert (want >= 0).sum() > 500 and front.any()
    assert np.array_equal(owner, want) and np.array_equal(depth, np.where(front, head_z, want_z))


@pytest.mark.parametrize("chunk", [footprints.PAIRS_PER_CHUNK, 300])
def test_a_strand_painting_is_every_splat_tested_over_the_strand_s_whole_box(monkeypatch, chunk):
    """``StrandPaint`` tests each segment splat over its own box only: the same pixels as the
    slow reference (every splat over the strand's whole box), in front of the head and behind it;
    also a few splats a chunk, and every strand painted in one pass (``paint_strands``)."""
    monkeypatch.setattr(footprints, "PAIRS_PER_CHUNK", chunk)
    style = template("spiky")
    layout, hair, _ = build(style)
    camera = head_camera(192, 192, head_center=style.head_center, head_radius=style.head_radius, yaw_deg=35.0)
    head_z, _ = footprints.head_hits(layout, camera)
    parts = particles_jit(layout, hair)
    uv, r, z = footprints.discs(camera, parts.position, parts.width)
    # Off the image's top-left corner as well (boxes clipped, pixel coordinates negative), and
    # off its bottom-right.
    views = [(uv, False), (uv - np.array([70.0, 60.0]), True), (uv + np.array([70.0, 60.0]), False)]
    hidden = clipped = 0
    strands = np.nonzero(layout.real_strands)[0]
    ends = np.concatenate([[0], np.cumsum(layout.size[strands])])
    index = np.concatenate([np.arange(layout.first[s], layout.first[s] + layout.size[s]) for s in strands])
    # Every strand of a view at once, as the trim paints its trials: as each painted alone.
    together = {id(v): dict(zip(strands, footprints.paint_strands(v[index], r[index], z[index], ends, head_z)))
                for v, _ in views}
    for (uv, shifted), s in [(v, s) for v in views for s in strands]:
        sl = slice(layout.first[s], layout.first[s] + layout.size[s])
        paint = footprints.StrandPaint(uv[sl], r[sl], z[sl], head_z)
        assert together[id(uv)][s].box == paint.box and np.array_equal(together[id(uv)][s].mask, paint.mask)
        u, rr, zz = uv[sl], r[sl], z[sl]
        ys = np.arange(paint.box[0].start, paint.box[0].stop) + 0.5
        xs = np.arange(paint.box[1].start, paint.box[1].stop) + 0.5
        nxt = np.minimum(np.arange(len(rr)) + 1, len(rr) - 1)
        inside = footprints.segment_mask(xs, ys, u, u[nxt] - u, rr, rr[nxt] - rr)
        front = (zz[:, None, None] > 0) & (zz[:, None, None] < head_z[paint.box][None])
        assert np.array_equal(paint.mask, np.any(inside & front, axis=0)), (s, shifted)
        hidden += int(np.sum(np.any(inside & ~front, axis=0) & ~paint.mask))
        clipped += shifted and paint.x0 == 0 and paint.y0 == 0 and np.min(u - rr[:, None]) < 0
    assert hidden > 0  # the view has splats the head hides: the test sees the depth test too
    assert clipped > 0


def test_cut_strands_follow_the_old_curve():
    layout, hair, _ = build(template("long"))
    keep = np.ones(layout.n_strands)
    keep[[0, 5]] = (0.6, 0.9)
    cut = trim.cut_strands(hair.points, layout.counts, keep)
    old = np.asarray(hair.points, np.float64)
    assert np.array_equal(cut[1:5], old[1:5]) and np.allclose(cut[:, 0], old[:, 0])  # roots stay
    curve, cum = dense_curve(old, layout.counts, samples=128, xp=np)
    new_curve, new_cum = dense_curve(cut, layout.counts, xp=np)
    for s, k in ((0, 0.6), (5, 0.9)):
        assert new_cum[s, -1] == pytest.approx(k * cum[s, -1], rel=0.02)
        # The new spline lies on the old one (within 1 % of its length; 0.4 to 0.7 % measured).
        gap = np.linalg.norm(new_curve[s][:, None] - curve[s][None], axis=-1).min(axis=1).max()
        assert gap < 0.01 * cum[s, -1]


def _long_template_view():
    """The long template seen from the front at 384 px: its layout, hair and camera, a function
    drawing the hair mask of any hair of its layout (the JAX renderer, hard), the strand each
    shown pixel belongs to, and how many pixels of each strand's last fifth show."""
    style = template("long")
    layout, hair, _ = build(style)
    size = 384
    camera = head_camera(size, size, head_center=style.head_center, head_radius=style.head_radius)
    render = Renderer(layout, size, size)

    def mask(h):
        return np.asarray(render(h, *_shading_and(camera, style)).coverage) > 0.5

    owner, _ = footprints.particle_footprints(layout, hair, camera)
    shown = np.asarray(layout.strand)[owner[owner >= 0]]
    tip_px = np.bincount(shown[np.asarray(layout.t)[owner[owner >= 0]] > 0.8], minlength=layout.n_strands)
    return layout, hair, camera, mask, shown, tip_px


def test_tip_trim_cuts_back_what_the_drawing_does_not_show():
    """A drawing of the long template with two strands shorter: the trim cuts those two back,
    not past the drawn length (where other hair lies under a tip, cutting on gains nothing, and
    the smallest cut is kept), and the render matches the drawing better; the drawing of the
    style itself is left alone."""
    layout, hair, camera, mask, _, tip_px = _long_template_view()
    # The two strands whose tips the view shows most (their last fifth's pixels).
    short = np.argsort(tip_px)[-2:]
    keep = np.ones(layout.n_strands)
    keep[short] = 0.7
    drawn = mask(HairParams(jnp.asarray(trim.cut_strands(hair.points, layout.counts, keep), jnp.float32),
                            hair.widths))
    trimmed, info = trim.trim_tips(layout, hair, camera, drawn)
    got = trim.tip_cuts(layout, hair, camera, drawn).keep
    assert set(np.nonzero(got < 1.0)[0]) >= set(short) and info["strands_cut"] <= 4
    assert np.all((got[short] >= 0.7 - 0.05) & (got[short] <= 0.9))
    assert iou(mask(trimmed), drawn) > iou(mask(hair), drawn) + 0.005
    _, untouched = trim.trim_tips(layout, hair, camera, mask(hair))
    assert untouched["strands_cut"] == untouched["strands_drawn_out"] == untouched["strands_swayed"] == 0
    assert untouched["strands_widened"] == untouched["strands_narrowed"] == 0


def test_cut_strands_draw_a_strand_on_along_its_tip():
    layout, hair, _ = build(template("long"))
    keep = np.ones(layout.n_strands)
    keep[3] = 1.2
    out = trim.cut_strands(hair.points, layout.counts, keep)
    old = np.asarray(hair.points, np.float64)
    curve, cum = dense_curve(old, layout.counts, samples=128, xp=np)
    new_curve, new_cum = dense_curve(out, layout.counts, samples=128, xp=np)
    assert new_cum[3, -1] == pytest.approx(1.2 * cum[3, -1], rel=0.02)
    assert np.allclose(out[3, 0], old[3, 0])  # the root stays
    # The old strand is the new one's first five sixths; past it, the new one runs on straight.
    gap = np.linalg.norm(curve[3][:, None] - new_curve[3][None], axis=-1).min(axis=1).max()
    assert gap < 0.01 * cum[3, -1]
    tip = new_curve[3][new_cum[3] > 1.02 * cum[3, -1]]
    d = np.diff(tip, axis=0)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    # Straight on, along the old curve's last stretch.
    last = curve[3][-1] - curve[3][np.searchsorted(cum[3], 0.95 * cum[3, -1])]
    assert np.min(d @ (last / np.linalg.norm(last))) > 0.99


def test_tip_trim_draws_out_and_widens_what_the_drawing_shows_more_of():
    """A drawing of the long template with two strands longer and one wider than the style's:
    the trim draws those two out and widens the third (and changes little else), and the render
    matches the drawing better."""
    layout, hair, camera, mask, shown, tip_px = _long_template_view()
    longer = np.argsort(tip_px)[-2:]
    wider = [s for s in np.argsort(np.bincount(shown, minlength=layout.n_strands))[::-1] if s not in longer][0]
    keep = np.ones(layout.n_strands)
    keep[longer] = 1.15
    widths = np.array(hair.widths)
    widths[wider] *= 1.25
    drawn = mask(HairParams(jnp.asarray(trim.cut_strands(hair.points, layout.counts, keep), jnp.float32),
                            jnp.asarray(widths, jnp.float32)))
    got = trim.tip_cuts(layout, hair, camera, drawn, max_length=np.inf)
    got_keep, got_scale = got.keep, got.scale
    assert np.all(got_keep[longer] >= 1.05) and np.sum(got_keep != 1.0) <= 4
    assert got_scale[wider] >= 1.1 and got_keep[wider] == 1.0
    trimmed, info = trim.trim_tips(layout, hair, camera, drawn)
    assert info["strands_drawn_out"] >= 2 and info["strands_widened"] >= 1
    assert iou(mask(trimmed), drawn) > iou(mask(hair), drawn) + 0.005


def test_sideways_moves_a_point_one_pixel_across_the_strand_on_screen():
    layout, hair, camera, _, _, _ = _long_template_view()
    for s in (0, 7, 20):
        c = int(layout.counts[s])
        pts = np.asarray(hair.points, np.float64)[s, :c]
        side = trim.sideways(camera, pts)
        uv0, _ = camera.project(jnp.asarray(pts))
        uv1, z1 = camera.project(jnp.asarray(pts + side))
        step = np.asarray(uv1, np.float64) - np.asarray(uv0, np.float64)
        chord = np.asarray(uv0[-1] - uv0[0], np.float64)
        assert np.allclose(np.linalg.norm(step, axis=1), 1.0, atol=1e-3)
        assert np.allclose(step @ chord, 0.0, atol=1e-3 * np.linalg.norm(chord))  # across it
        assert np.allclose(np.asarray(z1), np.asarray(camera.project(jnp.asarray(pts))[1]), atol=1e-5)  # same depth


@pytest.mark.parametrize("padded", [False, True])
def test_tip_trim_shifts_tips_to_where_the_drawing_shows_them(padded):
    """A drawing of the long template with two strands' tips shifted sideways, one bent at the
    tip and one turned about its root: the trim shifts those two the same way (by about as
    much) and few others, their roots stay, and the render matches the drawing better; also
    with the model padded to more control points a strand, as a fit pads its candidates."""
    layout, hair, camera, mask, _, tip_px = _long_template_view()
    if padded:
        layout, hair = pad_model(layout, hair, layout.n_strands, hair.points.shape[1] + 3, layout.n_specular)
        render = Renderer(layout, camera.width, camera.height)
        style = template("long")

        def mask(h):
            return np.asarray(render(h, *_shading_and(camera, style)).coverage) > 0.5
    moved = np.argsort(tip_px)[-2:]
    px, ramp = np.zeros(layout.n_strands), np.ones(layout.n_strands)
    px[moved], ramp[moved] = (6.0, 5.0), (2.0, 1.0)
    for s in moved:  # away from the head (a tip shifted into it is hidden there, and not tried)
        c = int(layout.counts[s])
        tip = np.asarray(hair.points, np.float64)[s, c - 1]
        px[s] *= np.sign(trim.sideways(camera, np.asarray(hair.points, np.float64)[s, :c])[-1]
                         @ (tip - np.asarray(layout.head_center, np.float64)))
    drawn_points = trim.sway_strands(hair.points, layout.counts, camera, px, ramp)
    old = np.asarray(hair.points, np.float64)
    assert np.allclose(drawn_points[:, 0], old[:, 0]) and not np.allclose(drawn_points, old)
    drawn = mask(HairParams(jnp.asarray(drawn_points, jnp.float32), hair.widths))
    got = trim.tip_cuts(layout, hair, camera, drawn)
    assert np.all(np.sign(got.sway_px[moved]) == np.sign(px[moved]))
    assert np.all(np.abs(got.sway_px[moved] - px[moved]) <= 3.0) and np.sum(got.sway_px != 0) <= 5
    trimmed, info = trim.trim_tips(layout, hair, camera, drawn)
    assert info["strands_swayed"] >= 2
    assert np.allclose(np.asarray(trimmed.points)[:, 0], old[:, 0], atol=1e-6)  # the roots stay
    assert iou(mask(trimmed), drawn) > iou(mask(hair), drawn) + 0.003


def test_a_second_trim_round_takes_a_shift_past_the_largest_one_tried():
    """A strand's tip drawn bent 40 px sideways, past the largest shift a round tries (24): one
    round gets part of the way, the second (which tries only the strands the first changed)
    takes away most of the error left; ``only`` leaves every other strand as it is."""
    layout, hair, camera, mask, _, tip_px = _long_template_view()
    s = int(np.argmax(tip_px))
    c = int(layout.counts[s])
    old = np.asarray(hair.points, np.float64)
    px, ramp = np.zeros(layout.n_strands), np.ones(layout.n_strands)
    px[s], ramp[s] = 40.0, 3.0
    px[s] *= np.sign(trim.sideways(camera, old[s, :c])[-1] @ (old[s, c - 1] - np.asarray(layout.head_center)))
    drawn_points = trim.sway_strands(hair.points, layout.counts, camera, px, ramp)
    drawn = mask(HairParams(jnp.asarray(drawn_points, jnp.float32), hair.widths))
    one, info_one = trim.trim_tips(layout, hair, camera, drawn, rounds=1)
    two, info_two = trim.trim_tips(layout, hair, camera, drawn, rounds=2)
    assert info_one["rounds"] == 1 and info_two["rounds"] == 2 and info_two["strands_retried"] >= 1
    # (0.984 and 0.996 here, from 0.963)
    assert 1.0 - iou(mask(two), drawn) < 0.5 * (1.0 - iou(mask(one), drawn)) < 0.5 * (1.0 - iou(mask(hair), drawn))
    only = np.zeros(layout.n_strands, bool)
    only[s] = True
    got = trim.tip_cuts(layout, hair, camera, drawn, only=only)
    assert got.sway_px[s] != 0.0
    assert np.all(got.keep[~only] == 1.0) and np.all(got.sway_px[~only] == 0.0) and np.all(got.scale[~only] == 1.0)


def test_trim_rounds_cut_no_strand_under_half_its_fitted_length():
    """Three locks hanging in front of the face, one drawn at a third of its length: the first
    round cuts it to half (KEEP's least), and the second, from there, would cut it to a third;
    no round may take a strand under half of its length as fitted, however their cuts compound.
    (The starting style given has a shorter strand, so its floor, SHORTEST of its shortest
    strand, is not the one that holds.)"""
    from tests.scenes import curtain

    style = curtain()
    layout, hair, _ = build(style)
    camera = head_camera(256, 256, head_center=style.head_center, head_radius=style.head_radius)
    keep = np.ones(layout.n_strands)
    keep[0] = 0.3
    cut = HairParams(jnp.asarray(trim.cut_strands(hair.points, layout.counts, keep), jnp.float32), hair.widths)
    count = np.zeros((256, 256), np.int32)
    for paint in footprints.strand_paintings(layout, cut, camera).values():
        paint.add_to(count, 1)
    keep[:] = (1.0, 1.0, 0.2)
    short = HairParams(jnp.asarray(trim.cut_strands(hair.points, layout.counts, keep), jnp.float32), hair.widths)
    before = trim.strand_lengths(layout, hair)
    assert trim.tip_cuts(layout, hair, camera, count > 0).keep[0] == trim.KEEP[0]  # the first round's cut
    two, info = trim.trim_tips(layout, hair, camera, count > 0, initial=short, rounds=2)
    assert info["rounds"] == 2 and info["length_kept_min"] >= 0.99 * trim.KEEP[0]
    assert np.all(trim.strand_lengths(layout, two) >= 0.99 * trim.KEEP[0] * before)


def _line_paint(x1: float, shape=(40, 70), y: float = 20.0, r: float = 3.0) -> footprints.StrandPaint:
    """A straight strand from x 5 to ``x1`` along row ``y``, its billboards ``r`` wide, nothing in
    front of it."""
    n = int(x1 - 5) + 1
    uv = np.stack([np.linspace(5.0, x1, n), np.full(n, y)], axis=1)
    return footprints.StrandPaint(uv, np.full(n, r), np.ones(n), np.full(shape, np.inf))


def test_the_trim_scores_a_strand_again_when_a_neighbour_s_change_lets_it_gain():
    """Two strands stray past the drawn hair over the same pixels, one also over pixels of its
    own. Cutting the second gains nothing while the first covers them; once the first is cut
    (its own stray pays for it), cutting the second takes them away and must be taken too."""
    drawn = np.zeros((40, 70), bool)
    drawn[:, :30] = True
    paint = {0: _line_paint(55.0), 1: _line_paint(45.0)}
    count = np.zeros(drawn.shape, np.int32)
    for p in paint.values():
        p.add_to(count, 1)
    trials = {s: [(0.5, "cut", _line_paint(27.0))] for s in paint}
    assert trim._best(trials[1], paint[1], count, drawn)[0] < trim.MIN_GAIN_PX  # alone it gains nothing
    assert trim._greedy(trials, paint, count, drawn) == {0: "cut", 1: "cut"}
    assert not np.any((count > 0) & ~drawn)


def test_the_trim_neither_draws_a_strand_into_the_head_nor_past_the_longest():
    """Drawn hair everywhere asks every strand to be longer: a strand whose tip points into the
    head is not drawn out (what it would add lies inside the head), and none is drawn out past
    the length cap: the trials' own (given a cap, none past it is tried), and in ``trim_tips`` the
    two that hold it together (the trials' and one on the spline laid through the new points;
    there either alone holds it, so that part fails only with both gone)."""
    layout, hair, camera, _, _, _ = _long_template_view()
    everywhere = np.ones((384, 384), bool)
    # Strand 0's tip turned to point at the head's centre: drawn on, it would go into the head.
    points = np.array(hair.points, np.float64)
    c = int(layout.counts[0])
    centre, radius = np.asarray(layout.head_center, np.float64), float(layout.head_radius)
    towards = (centre - points[0, c - 1]) / np.linalg.norm(centre - points[0, c - 1])
    points[0, c - 2] = points[0, c - 1] - 0.05 * radius * towards
    points[0, c - 1] += 0.05 * radius * towards
    bent = HairParams(jnp.asarray(points, jnp.float32), hair.widths)
    keep = trim.tip_cuts(layout, bent, camera, everywhere).keep
    assert keep[0] <= 1.0 and np.sum(keep > 1.0) >= 3
    lengths = trim.strand_lengths(layout, hair)
    # The trials' own cap: given a longest length, no trial past it is taken.
    cap = 1.1 * float(np.median(lengths))
    keep = trim.tip_cuts(layout, hair, camera, everywhere, max_length=cap).keep
    real = np.asarray(layout.real_strands)
    out = keep[real] > 1.0  # (strands already longer stay as they are)
    assert np.any(out) and np.all(keep[real][out] * lengths[out] <= cap + 1e-9)
    trimmed, info = trim.trim_tips(layout, hair, camera, everywhere)
    assert info["strands_drawn_out"] >= 3
    assert trim.strand_lengths(layout, trimmed).max() <= trim.LONGEST * lengths.max() + 1e-9


def test_a_strand_longer_than_the_cap_is_shifted_at_its_length_not_cut_to_the_cap():
    """A strand grown longer than the trim's length cap (growth lays strands as long as the
    drawn hair they go to) may be shifted sideways at its length (``tip_cuts``), and shaped so
    it keeps that length: it was cut to the cap instead, to half its length, and a fitted crown
    of spikes lost hair IoU 0.811 -> 0.744 in the trim's second round (flat seed 5444)."""
    layout, hair, camera, _, _, tip_px = _long_template_view()
    s = int(np.argmax(tip_px))
    lengths = trim.strand_lengths(layout, hair)
    n = layout.n_strands
    px = np.zeros(n)
    px[s] = 2.0
    got = trim.TipTrims(np.ones(n), px, np.ones(n), np.ones(n), 0.0, 0.0)
    shaped, kept = trim._shape(layout, hair, camera, got, longest=0.6 * float(lengths[s]))
    after = trim.strand_lengths(layout, shaped)
    assert kept[s] > 0.98 and after[s] > 0.98 * lengths[s]
    assert not np.allclose(np.asarray(shaped.points)[s], np.asarray(hair.points)[s])  # shifted
    others = np.arange(n) != s
    assert np.allclose(np.asarray(shaped.points)[others], np.asarray(hair.points)[others])


def _shading_and(camera, style):
    return build(style)[2], camera, Sharpness.hard()


def _strip_terms_by_loop(marked, d):
    """``optimise._strip_terms`` one group at a time: each run of marked samples (broken where
    ``spec_breaks`` says) merged into its mean point, which counts where it shows on the hair."""
    marked = np.asarray(marked) & (np.asarray(d.spec_strand) >= 0)
    uv, z, breaks = np.asarray(d.spec_uv, float), np.asarray(d.spec_z, float), np.asarray(d.spec_breaks)
    dt, zmax = np.asarray(d.highlight_dt), np.asarray(d.strip_z_max)
    runs = []
    for k in np.nonzero(marked)[0]:
        if runs and not breaks[k] and runs[-1][-1] == k - 1:
            runs[-1].append(k)
        else:
            runs.append([k])
    on = 0
    far, covered = 0.0, set()
    for group in runs:
        u, v = uv[group].mean(axis=0)
        x, y = int(np.clip(np.floor(u), 0, dt.shape[1] - 1)), int(np.clip(np.floor(v), 0, dt.shape[0] - 1))
        if z[group].mean() <= zmax[y, x]:
            on += 1
            far += min(dt[y, x], optimise.STRIP_FAR_PX) / optimise.STRIP_FAR_PX
            if dt[y, x] <= optimise.STRIP_NEAR_PX:
                covered.add(int(d.spec_strand[group[0]]))
    left, right, crossing = np.asarray(d.left), np.asarray(d.right), np.asarray(d.crossing)
    linked = [s in covered and (left[s] in covered or right[s] in covered) for s in range(len(crossing))]
    miss = float(np.sum(crossing * (1.0 - np.array(linked)))) / max(float(crossing.sum()), 1e-9)
    return far / max(on, 1), miss, len(runs), on


def test_strip_terms_match_a_group_by_group_loop():
    """The search scores tens of thousands of markings a call with the vectorised strip terms:
    they are the loop's, for random markings and for the highlights of lights round the sphere."""
    layout, hair, shading, camera, _, maps = _drawn(template("bob"), 96)
    # Padded as a fit pads it: samples of no strand (spec_strand -1) at the end.
    layout, hair = pad_model(layout, hair, layout.n_strands + 3, hair.points.shape[1] + 2, layout.n_specular + 40)
    d = optimise.shading_data(layout, hair, shading, camera, maps)
    assert bool(d.spec_breaks[0]) and float(d.crossing.sum()) > 0 and int(np.sum(np.asarray(d.spec_strand) < 0)) >= 40
    rng = np.random.default_rng(0)
    m = d.spec_uv.shape[0]
    markings = [np.zeros(m, bool), np.ones(m, bool)] + [rng.random(m) < p for p in (0.02, 0.1, 0.3, 0.6, 0.95)]
    v = optimise.ShadeVars.of(shading)
    for light in optimise.search_lights(camera)[::9]:
        spec = optimise._spec(jnp.asarray(light, jnp.float32), v.weight, jnp.exp(v.log_shininess), d)
        markings.append(np.asarray(spec > v.spec_threshold))
    terms = jax.jit(optimise._strip_terms)
    hits = 0
    for marked in markings:
        far, miss, groups, on = terms(jnp.asarray(marked), d)
        want = _strip_terms_by_loop(marked, d)
        assert (int(groups), int(on)) == want[2:], (int(groups), int(on), want)
        assert float(far) == pytest.approx(want[0], abs=1e-5) and float(miss) == pytest.approx(want[1], abs=1e-6)
        hits += want[1] < 1.0
    assert hits >= 3  # some lights put a linked strip on the drawn highlight


def test_the_shading_search_puts_a_moved_highlight_back():
    """The style's light turned 40 degrees away moves its highlight off the drawn one (Adam's
    Dice then has no gradient); the search brings it back where the renderer draws it."""
    truth = template("bob")
    layout, hair, shading, camera, layers, maps = _drawn(truth, 192)
    drawn = np.asarray(layers.highlight) > 0.5
    turn = np.radians(40.0)
    rot = np.array([[1, 0, 0], [0, np.cos(turn), -np.sin(turn)], [0, np.sin(turn), np.cos(turn)]])
    away = eqx.tree_at(lambda s: s.light_direction, shading,
                       jnp.asarray(rot @ np.asarray(shading.light_direction), jnp.float32))
    d = optimise.shading_data(layout, hair, away, camera, maps)
    assert not bool(optimise.touches_drawn_highlight(optimise.ShadeVars.of(away), d))
    assert float(optimise.shading_cost(optimise.ShadeVars.of(shading), d)) < \
        float(optimise.shading_cost(optimise.ShadeVars.of(away), d))
    v = optimise.ShadeVars.of(away)
    marked = optimise._spec(v.light, v.weight, jnp.exp(v.log_shininess), d) > v.spec_threshold
    assert float(optimise.tone_cost(v, d)) + float(optimise.strip_cost(marked, d)) == \
        pytest.approx(float(optimise.shading_cost(v, d)), abs=1e-6)
    cands = optimise.shading_candidates(layout, hair, away, camera, maps)
    labels = [c.label for c in cands]
    assert "fitted" in labels and len(set(labels)) == len(labels) <= 4
    assert [c.cost for c in cands] == sorted(c.cost for c in cands)  # least shading_cost first
    assert all(c.tone_cost <= c.cost + 1e-6 for c in cands)
    fitted = cands[labels.index("fitted")].shading
    np.testing.assert_allclose(fitted.light_direction, away.light_direction, atol=1e-6)  # Adam's, as it was
    found = cands[0].shading  # what refine_shading keeps
    got = np.asarray(Renderer(layout, 192, 192)(hair, found, camera, Sharpness.hard()).highlight) > 0.5
    assert got.any() and np.linalg.norm(_centroid(got) - _centroid(drawn)) < 8.0
    assert iou(got, drawn) > 0.3


def test_the_refinement_keeps_the_shading_whose_render_matches_the_drawn_highlight():
    """Of two shadings with the same tone errors, the one whose render spills its highlight
    strips past the drawn ones loses, though its ``shading_cost`` says otherwise: the render at
    the drawing's size decides, and its layers are what is returned."""
    layout, hair, shading, camera, layers, _ = _drawn(template("bob"), 192)
    drawn = np.asarray(layers.highlight) > 0.5
    spill = eqx.tree_at(lambda s: s.spec_threshold, shading, shading.spec_threshold * 0.3)
    renderer = Renderer(layout, 192, 192)
    render = lambda sh: renderer(hair, sh, camera, Sharpness.hard())  # noqa: E731
    assert np.sum(np.asarray(render(spill).highlight) > 0.5) > 1.3 * drawn.sum()  # it does spill
    cands = [optimise.ShadingCandidate("searched", spill, 0.1, 0.2, 0),
             optimise.ShadingCandidate("fitted", shading, 0.5, 0.2, 0)]
    chosen, got, info = refine.choose_shading(cands, render, drawn)
    assert chosen is shading and info["kept"] == "fitted"
    assert refine.highlight_miss(got.highlight, drawn) == 0.0
    assert info["cost_after"] == info["cost_before"] == 0.2
    assert refine.highlight_miss(np.zeros((4, 4)), np.zeros((4, 4), bool)) == 0.0  # none drawn, none rendered
    assert refine.highlight_miss(np.ones((4, 4)), np.zeros((4, 4), bool)) == 1.0


# ----------------------------------------------------------------------------- the example drawings


@pytest.fixture(scope="module")
def fitted_examples(tmp_path_factory):
    """The three example drawings fitted end to end with default settings and only the head box
    given: bob through ``diffhair demo`` (whose drawing it is), long through ``diffhair fit`` and
    swept through the library, by ``examples/fit_drawing.py`` (whose drawing it is)."""
    root = tmp_path_factory.mktemp("fits")
    for name, (file, box) in EXAMPLES.items():
        d = root / name
        if name == "bob":
            cmd = ["-m", "diffhair.cli", "demo", "--out", d]
        elif name == "long":
            cmd = ["-m", "diffhair.cli", "fit", DRAWINGS / file, "--out", d, "--head-box", ",".join(map(str, box))]
        else:
            cmd = [ROOT / "examples" / "fit_drawing.py", "--out", d]
        r = subprocess.run([sys.executable, *map(str, cmd)], capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
        if name == "swept":
            said = r.stdout.splitlines()
            assert any(line.startswith("template ") and "hair IoU" in line for line in said[-2:]), r.stdout
    return {name: root / name for name in EXAMPLES}


@pytest.mark.slow
def test_the_fit_pictures_example_makes_its_sheets_from_fits(fitted_examples, tmp_path):
    """``examples/make_fit_pictures.py --fits``: the docs' pictures and scores, made from the
    example fits (the example without ``--fits`` fits them first, with the same defaults)."""
    root = fitted_examples["bob"].parent
    r = subprocess.run([sys.executable, str(ROOT / "examples" / "make_fit_pictures.py"), "--fits", str(root),
                        "--out", str(tmp_path)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert sorted(summary) == sorted(EXAMPLES)
    for name in EXAMPLES:
        assert summary[name]["gt_hair_iou"] >= 0.92, summary[name]  # as the fits' own test asks
        assert summary[name]["template"] == json.loads((root / name / "report.json").read_text())["template"]
        with Image.open(tmp_path / f"{name}.turn.png") as im:
            turn = np.asarray(im)
        assert turn.shape[:2] == (256, 768)
        for third in np.split(turn[..., :3].astype(float), 3, axis=1):  # hair in every view
            assert (third.min(axis=-1) < 200).mean() > 0.1
        assert (tmp_path / f"{name}.compare.png").read_bytes() == (root / name / "compare.png").read_bytes()


@pytest.mark.slow
def test_demo_resumed_after_it_finished_is_the_same_fit(fitted_examples):
    """``diffhair demo --resume`` on a finished demo: the checkpoint holds every Adam step, so
    only the finish runs again, and it writes the very same style."""
    out = fitted_examples["bob"]
    first = (out / "style.json").read_bytes()
    r = subprocess.run([sys.executable, "-m", "diffhair.cli", "demo", "--out", str(out), "--resume"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "resuming at step 150 of 150" in r.stdout + r.stderr
    assert (out / "style.json").read_bytes() == first


@pytest.mark.slow
@pytest.mark.parametrize("name", list(EXAMPLES))
def test_example_drawings_fit_their_ground_truth(fitted_examples, name):
    out = fitted_examples[name]
    hair = _mask(DRAWINGS / f"{name}.hair.png")
    with Image.open(out / "hair.png") as im:
        got = np.asarray(im)[..., 3] > 127
    assert got.shape == hair.shape
    assert iou(got, hair) >= 0.92
    assert silhouette_chamfer(got, hair) <= 2.5
    rep = json.loads((out / "report.json").read_text())
    for k in ("hair_iou", "silhouette_chamfer_px", "outline_chamfer_px", "highlight_iou", "seconds", "steps",
              "template", "loss_history"):
        assert k in rep
    w, h = _image_info(DRAWINGS / EXAMPLES[name][0])[0]
    assert _image_info(out / "render.png") == ((w, h), "RGBA") and _image_info(out / "hair.png") == ((w, h), "RGBA")
    assert _image_info(out / "outline.png") == ((w, h), "L") == _image_info(out / "highlight.png")
    assert _image_info(out / "compare.png")[0][0] > 3 * w and (out / "loss.png").exists()


@pytest.mark.slow
def test_template_trials_pick_the_template_that_fits_line_art():
    """On the bob line art spiky matches best after the first trial round (it covers the head
    early; bob must move its locks), bob from step 24, and bob fits it far better (hair IoU
    0.954 against 0.861): the second round picks it."""
    from tqdm import tqdm

    target = prepare_target(load_drawing(DRAWINGS / "bob.lines.png"), "lines", EXAMPLES["bob"][1])
    options = FitOptions(mode="lines")  # 150 steps: the trials walk the schedule of a default fit
    cands = [Candidate(n, template(n), target, standard_sizes([]), options) for n in TEMPLATES]
    chosen, _, said = run._trials(cands, target, options, plan_config(cands, target), tqdm(disable=True), print)
    assert chosen.name == "bob" and len(chosen.history) == run.TRIAL_FINAL_STEPS, said
    assert said.startswith("template trials:") and "; then " in said


def test_the_trials_compare_the_hairs_shape_not_the_templates_light():
    """The trials run before the shading search, so a trial's tones and highlight are its
    template's own light's: the templates are ranked by coverage and outline alone, as the
    mode weighs them."""
    shape = {"coverage": 0.02, "outline": 0.15, "tone": 0.004, "highlight": 0.27}
    lit = {**shape, "tone": 0.0, "highlight": 0.0}
    for mode in ("color", "lines"):
        w = optimise.WEIGHTS[mode]
        assert run._image_loss(shape, mode) == run._image_loss(lit, mode) == w["coverage"] * 0.02 + w["outline"] * 0.15
    assert run._image_loss({**shape, "outline": 0.16}, "color") > run._image_loss(shape, "color")


@pytest.mark.slow
@pytest.mark.parametrize("name", list(EXAMPLES))
def test_example_highlights_land_where_drawn(fitted_examples, name):
    out = fitted_examples[name]
    high = _mask(DRAWINGS / f"{name}.highlight.png")
    hl = _mask(out / "highlight.png")
    assert hl.any(), "no highlight"
    # In the right place: its centre within a tenth of the head box (plus 6 px) of the drawn one's.
    box = EXAMPLES[name][1]
    assert np.linalg.norm(_centroid(hl) - _centroid(high)) < 0.1 * (box[2] - box[0]) + 6
    assert iou(hl, high) > 0.2


def test_a_strand_fitted_into_a_hook_is_unbent_to_the_templates_curvature():
    """Adam may fold a lock on itself where one view shows only its outline (the swept example
    did so on an AVX-512 machine: 3.1 rad of turning where bob's strands turn at most 1.7). Such
    a strand is blended back towards its initial shape until it turns no more than the starting
    style allows; its root stays, and strands within the limit are not touched."""
    counts = np.array([7, 7, 7])
    t = np.linspace(0.0, 1.0, 7)[:, None]
    straight = np.array([0.0, 1.0, 0.0]) + t * np.array([0.0, -1.0, 0.3])
    bent = np.array([0.5, 1.0, 0.0]) + np.hstack([0.6 * np.sin(2.0 * t), -0.8 * t, 0.1 * t])  # turns ~1.2 rad
    initial = np.stack([straight, bent, straight + [0.0, 0.0, 0.2]])
    # Strand 0 fitted into a hook (its tip folded back up), strand 1 bent a little more, strand 2
    # a padding strand (not real) left hooked.
    hook = straight.copy()
    hook[4:] = hook[3] + np.array([[0.15, 0.1, 0.0], [0.25, 0.3, 0.0], [0.2, 0.5, 0.05]])
    fitted = np.stack([hook, bent * [1.1, 1.0, 1.0], hook + [0.0, 0.0, 0.2]])
    real = np.array([True, True, False])
    far = dict(head_center=np.zeros(3), head_radius=0.0)
    turning = lambda p: losses.plausibility(p, counts, **far)["turning"]  # noqa: E731
    limit = turning(initial)[real].max() + losses.TURN_SLACK
    assert turning(fitted)[0] > limit + 1.0 and turning(fitted)[1] < limit

    pts, unbent = losses.limit_turning(fitted, initial, counts, real)

    assert unbent == [0]
    assert limit - 0.05 < turning(pts)[0] <= limit  # as little unbending as it takes
    np.testing.assert_array_equal(pts[0, 0], fitted[0, 0])  # the root stays on the scalp
    np.testing.assert_array_equal(pts[1:], fitted[1:])
    # Moved towards the initial shape, not all the way back to it.
    assert 0.0 < np.abs(pts[0] - fitted[0]).max() < np.abs(initial[0] - fitted[0]).max()


def _image_info(path: Path):
    with Image.open(path) as im:
        return im.size, im.mode


@pytest.mark.slow
@pytest.mark.parametrize("name", list(EXAMPLES))
def test_fits_stay_plausible_from_other_angles(fitted_examples, name):
    out = fitted_examples[name]
    style = load_style(out / "style.json")
    rep = json.loads((out / "report.json").read_text())
    base = template(rep["template"])
    layout, hair, shading = build(style, settle=False)
    geo = losses.plausibility(np.asarray(hair.points), layout.counts, style.head_center, style.head_radius)
    _, hair0, _ = build(base)
    ref = losses.plausibility(np.asarray(hair0.points), layout.counts, base.head_center, base.head_radius)
    assert geo["inside_head"] == 0
    # Adam keeps every strand within 0.85 - 1.15 of the template's lengths; then the trim cuts a
    # strand the drawing shows shorter, to no less than trim.KEEP[0] of its fitted length (the
    # report's length_kept_min: on bob, a strand behind the crown that Adam raised past the drawn
    # outline is cut to 0.55 of it), so the shortest strand may be shorter by that share.
    cut = min(rep["trim"]["length_kept_min"], 1.0)
    assert cut >= trim.KEEP[0] - 1e-6
    assert ref["length"].min() * 0.85 * cut <= geo["length"].min() and geo["length"].max() <= ref["length"].max() * 1.15
    assert geo["turning"].max() <= ref["turning"].max() + losses.TURN_SLACK
    cameras = [head_camera(128, 128, head_center=style.head_center, head_radius=style.head_radius, yaw_deg=yaw)
               for yaw in (-30.0, 30.0)]
    renderer = Renderer(layout, 128, 128)
    renderer.plan_views([(hair, shading, camera) for camera in cameras], Sharpness.hard())  # one compile for both
    for camera in cameras:
        layers = renderer(hair, shading, camera, Sharpness.hard())
        cov = np.asarray(layers.coverage)
        assert np.isfinite(np.asarray(layers.composite)).all() and (cov > 0.5).mean() > 0.05
