"""Growth (fit/grow.py): hidden strands laid along drawn hair that nothing covers."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from scipy import ndimage

from diffhair.camera import head_camera
from diffhair.fit import FitInterrupted, FitOptions, fit, footprints, grow, run
from diffhair.fit.drawings import generate, save
from diffhair.fit.source import save_mask
from diffhair.fit.metrics import iou
from diffhair.model import build
from diffhair.templates import template


def _band(shape, a, b, width) -> np.ndarray:
    """Pixels within width / 2 of the segment a-b ((x, y) pixel coordinates)."""
    yy, xx = np.mgrid[0:shape[0], 0:shape[1]] + 0.5
    a, b = np.asarray(a, float), np.asarray(b, float)
    d = b - a
    u = np.clip(((xx - a[0]) * d[0] + (yy - a[1]) * d[1]) / (d @ d), 0.0, 1.0)
    return (xx - a[0] - u * d[0]) ** 2 + (yy - a[1] - u * d[1]) ** 2 <= (width / 2) ** 2


def test_uncovered_regions_are_regions_not_slivers():
    """A drawn bar past the covered hair is a region; a one-pixel sliver along the covered hair's
    edge and a speck are not."""
    owner = np.full((96, 96), -1)
    owner[20:60, 20:60] = 7
    hair = owner >= 0
    hair[20:60, 60] = True  # a sliver
    hair[5:7, 5:7] = True  # a speck
    bar = _band(hair.shape, (40, 60), (40, 92), 10) & (owner < 0)
    hair |= bar
    regions = grow.uncovered_regions(owner, hair)
    assert len(regions) == 1
    assert iou(regions[0], bar) > 0.8


def test_a_thin_tuft_is_a_region_where_it_reaches_far_from_the_covered_hair():
    """An ahoge (a tuft 3 px thick, too thin for the opening) rising 20 px from the covered hair
    is grown into; a stub of the same thickness reaching 6 px, a sliver along the edge and the
    tuft's own root pixels next to the covered hair are not, and the bar still comes first."""
    owner = np.full((96, 96), -1)
    owner[40:80, 20:60] = 7
    hair = owner >= 0
    hair[40:80, 60] = True  # a sliver along the right edge
    tuft = _band(hair.shape, (30, 40), (34, 20), 3) & (owner < 0)
    stub = _band(hair.shape, (50, 40), (50, 34), 3) & (owner < 0)
    bar = _band(hair.shape, (40, 66), (90, 66), 10) & (owner < 0) & ~ndimage.binary_dilation(owner >= 0, iterations=2)
    hair |= tuft | stub | bar
    regions = grow.uncovered_regions(owner, hair)
    assert len(regions) == 1 and iou(regions[0], bar) > 0.8  # the opening takes the tuft away
    tufts = grow.uncovered_tufts(owner, hair, 12, regions)
    assert len(tufts) == 1
    assert tufts[0].sum() >= 0.8 * tuft.sum() and not (tufts[0] & ~tuft).any()
    reach = ndimage.distance_transform_edt(owner < 0)
    assert reach[tufts[0]].min() > 1.5 and reach[tufts[0]].max() >= 18
    assert grow.uncovered_tufts(owner, hair, 25, regions) == []  # it reaches under 25 px
    # The bar, a region already, is no tuft too (it reaches 30 px).
    assert len(grow.uncovered_tufts(owner, hair, 12)) == 2 and len(grow.uncovered_tufts(owner, hair, 12, regions)) == 1


def test_runs_under_follows_a_polyline_over_the_mask():
    mask = np.zeros((40, 40), bool)
    mask[10:30, 5:35] = True
    assert grow.runs_under(np.array([[6.0, 20.0], [34.0, 20.0]]), mask)
    assert not grow.runs_under(np.array([[6.0, 20.0], [34.0, 38.0]]), mask)  # leaves it at the bottom
    assert grow.runs_under(np.array([[6.0, 20.0], [20.0, 33.0]]), mask, share=0.7)


def test_the_middle_line_runs_from_the_covered_hair_to_the_far_end():
    covered = np.zeros((128, 128), bool)
    covered[10:50, 30:90] = True
    region = _band(covered.shape, (40, 48), (100, 120), 12) & ~covered
    path, thick = grow.middle_line(region, covered, np.array([60.0, 30.0]))
    assert np.hypot(*(path[0] - (40, 50))) < 6  # where the band leaves the covered hair
    assert np.hypot(*(path[-1] - (100, 120))) < 8  # its far end
    assert 9 <= thick <= 14
    # The line keeps to the band's middle: away from the ends, it is at least 4 px in.
    edge = ndimage.distance_transform_edt(region)
    mid = path[len(path) // 5: -len(path) // 5].astype(int)
    assert edge[mid[:, 1], mid[:, 0]].min() >= 4


def _crown_of_spikes(tips, widths, ring=8, low=80):
    """A covered cap (a disc) and a drawn gap round its top: a ring ``ring`` px wide down to row
    ``low``, and a spike of each width to each tip."""
    yy, xx = np.mgrid[0:128, 0:128] + 0.5
    covered = (xx - 64) ** 2 + (yy - 80) ** 2 <= 30 ** 2
    region = ((xx - 64) ** 2 + (yy - 80) ** 2 <= (30 + ring) ** 2) & (yy < low)
    for t, width in zip(tips, widths):
        d = np.subtract(t, (64, 80)) / np.hypot(*np.subtract(t, (64, 80)))
        region |= _band(covered.shape, (64 + 34 * d[0], 80 + 34 * d[1]), t, width)
    return region & ~covered, covered


def test_each_spike_of_a_crown_that_one_gap_joins_gets_its_line():
    """Three spikes joined by a ring round the covered cap are one gap; a line runs to each tip
    (one line would cover one spike), each as thick as its own spike, each an unbroken path from
    the covered hair. Across a ring twice as wide no line runs (its far side is no branch). A
    plain band, and a thick one, get one line: its sides are no branch."""
    tips, widths = [(20, 30), (64, 10), (108, 34)], [6, 14, 10]
    head = np.array([64.0, 80.0])
    for ring, low in ((8, 80), (16, 80), (16, 60)):
        region, covered = _crown_of_spikes(tips, widths, ring, low)
        lines = grow.branch_lines(region, covered, head, 12, 8)
        # Each line ends at a tip or, where the ring is long enough for a line, at its ends.
        ends = [path[-1] for path, _ in lines]
        assert all(min(np.hypot(*(e - t)) for t in tips) < 8 or e[1] > low - 8 for e in ends), (ring, ends)
        assert len(lines) <= 5 and (ring == 16 or len(lines) == 3)
        near = ndimage.binary_dilation(covered, iterations=3)
        for t, width in zip(tips, widths):
            (path, thick), = [line for line in lines if np.hypot(*(line[0][-1] - t)) < 8]
            if ring == 8 or np.hypot(*(path[0] - head)) > 36:  # not the first line, along the ring
                assert abs(thick - width) <= 2.5, (ring, t, thick)
            assert np.abs(np.diff(path, axis=0)).max() <= 1.0
            r, c = path[0].astype(int)[::-1]
            assert near[r, c]
    region, covered = _crown_of_spikes(tips, widths)
    assert len(grow.branch_lines(region, covered, head, 12, 2)) == 2  # at most
    assert len(grow.branch_lines(region, covered, head, 60, 8)) == 1  # too short
    cap = np.zeros_like(covered)
    cap[10:50, 30:90] = True
    for width in (12, 26):
        band = _band(cap.shape, (40, 48), (100, 120), width) & ~cap
        assert len(grow.branch_lines(band, cap, np.array([60.0, 30.0]), 12, 8)) == 1


def _long_view(size=128):
    style = template("long")
    layout, hair, _ = build(style)
    camera = head_camera(size, size, head_center=style.head_center, head_radius=style.head_radius)
    return layout, hair, camera


def test_regrow_lays_hidden_strands_along_a_drawn_tail():
    """A drawing of the long template with a twin tail added beside it: strands the silhouette
    does not need (none covers more than a few pixels alone) are laid along the tail, rooted on
    the scalp, and cover it; the hair that was drawn is still covered; the other strands are
    untouched, bit for bit; the model keeps its sizes."""
    layout, hair, camera = _long_view()
    owner, _ = footprints.particle_footprints(layout, hair, camera)
    shown = owner >= 0
    ys, xs = np.nonzero(shown)
    right, mid_y = xs.max(), int(np.median(ys))
    tail = _band(shown.shape, (right - 4, mid_y - 20), (min(right + 30, 126), 124), 14) & ~shown
    drawn = shown | tail
    grown, info = grow.regrow(layout, hair, camera, drawn)
    assert info.gaps == info.regions == info.lines == 1 and 1 <= len(info.strands) <= grow.MAX_ACROSS
    assert info.line().startswith(f"grew {len(info.strands)} strands into 1 of 1 uncovered regions")
    strand = np.asarray(layout.strand)
    alone = footprints.exclusive_pixels(footprints.strand_paintings(layout, hair, camera), shown.shape)
    assert all(alone[s] <= grow.ALONE_PIXELS for s in info.strands)
    others = np.setdiff1d(np.arange(layout.n_strands), info.strands)
    assert np.array_equal(np.asarray(grown.points)[others], np.asarray(hair.points)[others])
    assert np.array_equal(np.asarray(grown.widths)[others], np.asarray(hair.widths)[others])
    assert grown.points.shape == hair.points.shape and grown.points.dtype == hair.points.dtype
    roots = np.asarray(grown.points)[list(info.strands), 0]
    assert np.allclose(np.linalg.norm(roots - np.asarray(layout.head_center), axis=1), float(layout.head_radius),
                       atol=0.05)
    after, _ = footprints.particle_footprints(layout, grown, camera)
    new = np.isin(strand[np.maximum(after, 0)], info.strands) & (after >= 0)
    assert (new & tail).sum() > 0.6 * tail.sum()
    assert (shown & (after < 0)).sum() <= grow.ALONE_PIXELS * len(info.strands)
    assert (new & ~drawn).sum() < 0.35 * tail.sum()  # the lock's ends taper; it stays in the tail


def test_a_lock_drawn_over_the_face_is_grown_in_front_of_it():
    """A lock hanging from the fringe over the face (where the head, not hair, shows): the strands
    laid along it run in front of the head, so they show there; at the head centre's depth the
    face would hide them, and the gap would stay."""
    layout, hair, camera = _long_view()
    owner, _ = footprints.particle_footprints(layout, hair, camera)
    face = owner == footprints.HEAD
    ys, xs = np.nonzero(face)
    cx, top = int(np.median(xs)), int(np.percentile(ys, 10))  # below the fringe (past a few gaps above)
    lock = _band(face.shape, (cx, top - 4), (cx + 4, top + 14), 9) & face  # clear of the chin
    assert lock.sum() > 100
    shown = owner >= 0
    drawn = shown | lock
    grown, info = grow.regrow(layout, hair, camera, drawn)
    assert info.regions == 1 and info.strands
    after, _ = footprints.particle_footprints(layout, grown, camera)
    strand = np.asarray(layout.strand)
    new = np.isin(strand[np.maximum(after, 0)], info.strands) & (after >= 0)
    assert (new & lock).sum() > 0.6 * lock.sum()
    assert (new & ~drawn).sum() < 0.35 * lock.sum()  # it stays in the lock
    assert (shown & (after < 0)).sum() <= grow.ALONE_PIXELS * len(info.strands)


def test_an_ahoge_is_grown_from_the_crown_and_a_stray_tuft_is_not():
    """A thin tuft rising from the crown gets a strand from the scalp, thin as the tuft, that
    covers it; a tuft as thin lying off the hair, where a strand from the scalp would cross the
    background to reach it, gets none."""
    layout, hair, camera = _long_view()
    owner, _ = footprints.particle_footprints(layout, hair, camera)
    shown = owner >= 0
    ys, xs = np.nonzero(shown)
    cx = int(np.median(xs))
    top = int(ys[xs == cx].min())
    radius_px = float(layout.head_radius) * grow._pixels_per_unit(camera, np.asarray(layout.head_center)[None])
    rise = 0.7 * radius_px
    assert rise >= 12 and top - rise > 2
    ahoge = _band(shown.shape, (cx, top + 1), (cx + 4, top - rise), 3.5) & ~shown
    grown, info = grow.regrow(layout, hair, camera, shown | ahoge)
    assert info.regions == 1 and len(info.strands) == 1
    after, _ = footprints.particle_footprints(layout, grown, camera)
    new = (after >= 0) & np.isin(np.asarray(layout.strand)[np.maximum(after, 0)], info.strands)
    assert (new & ahoge).sum() > 0.6 * ahoge.sum()
    assert (new & ~(shown | ahoge)).sum() < 0.5 * ahoge.sum()  # as thin as the tuft
    stray = _band(shown.shape, (4, 122), (4 + rise, 122), 3.5) & ~shown
    assert stray.sum() > 30
    grown, info = grow.regrow(layout, hair, camera, shown | stray)
    assert info.gaps == 1 and info.strands == ()
    assert np.array_equal(np.asarray(grown.points), np.asarray(hair.points))


def test_the_hidden_strands_kept_at_the_back_are_the_farthest_back():
    style = template("bob")  # 19 of its 49 strands are hidden from the front, and 8 stay
    layout, hair, _ = build(style)
    camera = head_camera(128, 128, head_center=style.head_center, head_radius=style.head_radius)
    owner, _ = footprints.particle_footprints(layout, hair, camera)
    real = np.nonzero(layout.real_strands)[0]
    shown = np.bincount(np.asarray(layout.strand)[owner[owner >= 0]], minlength=layout.n_strands)
    alone = footprints.exclusive_pixels(footprints.strand_paintings(layout, hair, camera), owner.shape)
    hidden = {int(s) for s in real if shown[s] <= grow.HIDDEN_PIXELS}
    kept = hidden - set(grow.free_strands(layout, hair, camera, owner))
    hidden -= {s for s in kept if alone[s] > grow.ALONE_PIXELS}  # held for what they alone cover
    kept &= hidden
    assert len(kept) == min(len(hidden), int(np.ceil(grow.KEEP_HIDDEN * len(real)))) > 0
    depth = np.asarray(camera.to_camera(hair.points))[..., 2]
    mean = {s: depth[s, :int(layout.counts[s])].mean() for s in hidden}
    assert min(mean[s] for s in kept) >= max(mean[s] for s in hidden - kept)


def test_regrow_leaves_covered_hair_alone():
    layout, hair, camera = _long_view()
    owner, _ = footprints.particle_footprints(layout, hair, camera)
    grown, info = grow.regrow(layout, hair, camera, owner >= 0)
    assert info.strands == () and info.regions == 0 and info.gaps == 0
    assert grown is hair
    assert info.line() == "no uncovered hair to grow into"


@pytest.mark.slow
def test_a_fit_grows_the_twin_tails_no_template_has_and_resumes_across_it(tmp_path):
    """A generated twin-tail drawing (a tuning seed) fitted from the bob template: with growth the
    tails are covered and the hair IoU is well above the fit without; the report lists what grew;
    a fit interrupted after the first growth event and resumed is the uninterrupted one."""
    d = generate(7, 256)
    drawing, mask = tmp_path / "drawing.png", tmp_path / "hair.png"
    save(d, drawing)
    save_mask(mask, d.hair, d.hair.shape[::-1])
    options = FitOptions(head_box=d.face_box, hair_mask=str(mask), template="bob", steps=24, size=96,
                         refine=False, trim=False)  # neither bears on growth; both cost compiles
    quiet = dict(progress=False, log=lambda *_: None)
    grown = fit(drawing, tmp_path / "grown", options, **quiet)
    plain = fit(drawing, tmp_path / "plain", dataclasses.replace(options, grow=False), **quiet)
    events = grown.report["grow"]
    assert [e["step"] for e in events] == list(run.grow_steps(24)) and events[0]["strands"]
    assert plain.report["grow"] == []
    iou_grown = iou(np.asarray(grown.layers.coverage) > 0.5, d.hair)
    iou_plain = iou(np.asarray(plain.layers.coverage) > 0.5, d.hair)
    print(f"hair IoU {iou_grown:.3f} grown, {iou_plain:.3f} without")
    assert iou_grown > iou_plain + 0.1, (iou_grown, iou_plain)

    # Stopped two steps after the first event, just before the second (the checkpoint's step is
    # a growth step), and inside the second (as it logs): each resumed is the uninterrupted fit.
    first, second = run.grow_steps(24)

    def stop_at(n):
        def on_step(step, history):
            if step == n:
                raise KeyboardInterrupt
        return on_step

    def log_stops(line):  # every event logs what it found ("... uncovered ...")
        if log_stops.armed and "uncovered" in line:
            log_stops.armed = False
            raise KeyboardInterrupt

    log_stops.armed = False
    for name, kwargs in (("cut_after", dict(on_step=stop_at(first + 2))), ("cut_at", dict(on_step=stop_at(second))),
                         ("cut_mid", dict(on_step=lambda step, h: setattr(log_stops, "armed", step > first),
                                          log=log_stops))):
        with pytest.raises(FitInterrupted):
            fit(drawing, tmp_path / name, options, progress=False, **({"log": lambda *_: None} | kwargs))
        fit(drawing, tmp_path / name, options, resume=True, **quiet)
        assert (tmp_path / name / "style.json").read_bytes() == (tmp_path / "grown" / "style.json").read_bytes(), name
        assert json.loads((tmp_path / name / "report.json").read_text())["grow"] == events, name


def test_unproject_is_the_inverse_of_the_camera_projection():
    """On a turned, tilted, rolled camera and a non-square image (a transposed rotation would
    pass a front view, whose rotation is symmetric)."""
    camera = head_camera(120, 90, head_center=(0.1, 0.2, -0.1), head_radius=1.0, yaw_deg=25.0, pitch_deg=10.0,
                         roll_deg=12.0)
    uv = np.array([[3.5, 7.25], [60.0, 45.0], [118.0, 80.5]])
    world = grow._unproject(camera, uv, 7.5)
    back, depth = camera.project(world)
    assert np.allclose(np.asarray(back), uv, atol=1e-3) and np.allclose(np.asarray(depth), 7.5, atol=1e-4)
