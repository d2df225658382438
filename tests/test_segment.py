"""Finding the hair and the face (fit/segment.py, fit/face.py, fit/layered.py, fit/source.py) and
the CLI round them: ``diffhair segment``, ``fit --hair-mask``, layered PSD/ORA drawings.

Generated drawings (fit/drawings.py) are scored on seeds of the tuning range (below 1000): these
tests hold what was reached there; docs/fitting.md reports the held-out range."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from scipy import ndimage
from skimage import color

from diffhair.cli import main
from diffhair.fit.drawings import generate
from diffhair.fit.face import find_face
from diffhair.fit.layered import read_layered, write_ora
from diffhair.fit.metrics import iou
from diffhair.fit.segment import segment
from diffhair.fit.metrics import box_iou

DRAWINGS = Path(__file__).resolve().parent.parent / "docs" / "drawings"
BOB_BOX = (151, 145, 361, 355)


def _open(path) -> Image.Image:
    with Image.open(path) as img:
        img.load()
        return img.copy()


def _truth(name: str) -> np.ndarray:
    return np.asarray(_open(DRAWINGS / f"{name}.hair.png").convert("L")) > 127


def _rgb(path: Path) -> np.ndarray:
    return np.asarray(_open(path).convert("RGB"), np.float64) / 255.0


def _one_line_exit_2(capsys, argv, needle: str) -> None:
    assert main([str(a) for a in argv]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith("diffhair: error:") and needle in err, err


@pytest.mark.parametrize("mode", ["color", "lines"])
def test_segments_the_example_drawings(mode):
    boxes = {"bob": BOB_BOX, "long": (161, 120, 351, 310), "swept": (150, 140, 330, 320)}
    for name, box in boxes.items():
        path = DRAWINGS / (f"{name}.lines.png" if mode == "lines" else f"{name}.{'jpg' if name == 'swept' else 'png'}")
        seg = segment(_rgb(path), box, mode)
        assert iou(seg.hair, _truth(name)) > (0.97 if mode == "color" else 0.95), name
        assert seg.confidence > 0.9


@pytest.mark.slow
def test_segments_generated_illustrations():
    """Backgrounds, black/white/skin-like hair, soft and airbrushed shading, glasses, collars,
    headsets, tilt: the segmentation of generated drawings holds its tuning-range level, and the
    old palette classification does not (the test can tell the two apart)."""
    from diffhair.fit.target import HAIR, HIGHLIGHT, _classify_color

    new, old = [], []
    for seed in (3, 7, 11, 13, 20, 33):
        d = generate(seed, 384, "color")
        new.append(iou(segment(d.rgb, d.face_box, "color").hair, d.hair))
        labels = _classify_color(d.rgb, d.face_box)[0]
        old.append(iou((labels == HAIR) | (labels == HIGHLIGHT), d.hair))
    assert np.mean(new) > 0.82 and min(new) > 0.65, new
    assert np.mean(new) > np.mean(old) + 0.2, (new, old)


def test_flat_drawings_are_heads_alone_on_plain_paper():
    """The generator's docs/drawings kind: upright, outlined, flat cel, no body, face features
    or accessories, no soft edges or compression."""
    for seed in (0, 1, 5):
        d = generate(seed, 256, "flat")
        t = d.traits
        assert t["background"] == "paper" and t["shading"] == "flat" and abs(t["tilt_deg"]) <= 3
        assert not {"accessory", "glasses", "hand", "collar", "blush", "jpeg", "soft_edges"} & set(t)
        assert d.hair_lines.any() and d.kind == "flat"
        # Away from the hair and the face: one plain paper colour.
        x0, y0, x1, y1 = d.face_box
        head = d.hair.copy()
        head[int(y0) - 4:int(y1) + 8, int(x0) - 4:int(x1) + 4] = True
        away = ~ndimage.binary_dilation(head, iterations=3)
        assert away.mean() > 0.2
        paper = np.median(d.rgb[away], axis=0)
        assert paper.min() > 0.85
        assert np.mean(np.abs(d.rgb[away] - paper).max(axis=-1) < 0.01) > 0.999  # but thin tips' ink
    with pytest.raises(ValueError, match="kind"):
        generate(0, 64, "sketch")


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 11, 39, 5095])
def test_long_hair_below_a_head_drawn_alone_is_hair(seed):
    """A head drawn alone (no neck under the chin) with long hair whose shadow band runs off the
    drawing's bottom: the shadow is the hair's, not the background's, and no body is looked for
    under the chin (0.28, 0.34 and 0.31 IoU before, the shadow sheet lost). Once the sheet was
    found, seed 5095's palette mask agreed with it and took its place, face and all (0.87)."""
    d = generate(seed, 512, "flat")
    assert d.traits["style"] == "long"
    assert iou(segment(d.rgb, d.face_box, "color").hair, d.hair) > 0.97


def test_a_head_drawn_alone_has_hair_or_the_ground_under_its_chin():
    """The column under the chin (Lab colours) of a head drawn alone shows its long hair or,
    between twin tails, the paper (near the lightest shades of the face and of light hair, and
    nearer the paper itself); a neck or a collar there is a body's."""
    from diffhair.fit.segment import head_drawn_alone

    lab = lambda *rgb: color.rgb2lab(np.array([rgb], float))  # noqa: E731
    classes = {"hair": lab(0.25, 0.15, 0.1), "face": lab(0.98, 0.88, 0.8), "background": lab(0.99, 0.98, 0.95)}
    column = lambda rgb: np.repeat(lab(*rgb), 50, axis=0)  # noqa: E731
    assert head_drawn_alone(column((0.99, 0.98, 0.95)), classes)  # the paper
    assert head_drawn_alone(column((0.25, 0.15, 0.1)), classes)  # the hair
    assert not head_drawn_alone(column((0.93, 0.8, 0.72)), classes)  # a neck in the face's shade
    assert not head_drawn_alone(column((0.2, 0.3, 0.7)), classes)  # a collar
    assert not head_drawn_alone(np.concatenate([column((0.99, 0.98, 0.95)), column((0.93, 0.8, 0.72))[:10]]), classes)


def test_twin_tails_beside_a_head_drawn_alone_keep_their_shadow():
    """Flat tuning seed 22: light twin tails whose shadow runs off the bottom, the paper under
    the chin. Taken for a neck's ground, a body was looked for there, and below the face only
    the hair's own colours were allowed: both shadows were lost (0.667)."""
    d = generate(22, 512, "flat")
    assert iou(segment(d.rgb, d.face_box, "color").hair, d.hair) > 0.97


@pytest.mark.slow
@pytest.mark.parametrize("seed, kind, what", [
    (41, "color", "black clothes cut off from black hair by a faint step"),
    (78, "color", "black hair on a dark ground"),
    (92, "color", "the shadow band of twin tails running off the drawing"),
    (55, "color", "hair of the skin's colour running into the face"),
    (37, "color", "a dark collar that black hair falls over, and a headset"),
    (15, "color", "hair below a headset's ear cup"),
    (7, "color", "airbrushed twin tails darkening off the drawing's edges into a dark ground"),
    (0, "lines", "the clothes' region beside twin tails"),
    (32, "lines", "twin tails whose lines run off the drawing's sides and bottom"),
    (1, "lines", "hatched twin tails off the drawing's bottom"),
    (44, "lines", "the background between a twin tail and the neck"),
    (38, "lines", "the neck, the ears and the gaps beside it under twin tails"),
    (136, "lines", "long hair behind a headset's cups, its lines cut there"),
])
def test_tells_hair_from_what_touches_it(seed, kind, what):
    """Each of these drawings lost its hair, or took something else for it, before the rules
    that tell them apart (0.42, 0.19, 0.56, 0.69, 0.63, 0.74, 0.73, 0.33, 0.38, 0.43, 0.57, 0.57
    IoU then, and 0.70 for seed 136 when its headset's cups first went and the hair behind them
    with them); the
    line drawings of seeds 0, 32 and 1 scored 0.63, 0.75 and 0.76 before the rules for what
    lies round the face among the hair (segment_lines: the neck, the ears, the gaps)."""
    d = generate(seed, 512, kind)
    assert iou(segment(d.rgb, d.face_box, kind).hair, d.hair) > (0.75 if kind == "color" else 0.85), what


@pytest.mark.slow
def test_a_collar_and_a_band_of_the_ground_are_left_out():
    """Seed 20: tilted twin tails grow into the near arm of a dark collar but not as far as the
    chest, so the collar is left out as a piece of the whole drawing (0.76 IoU when only the
    grown hair's pieces were looked at). Seed 187: white airbrushed hair on a grey gradient,
    where running on into the ground's shade would take a band of it from side to side (extras
    0.93 of the true hair's area then, 0.38 with the band refused)."""
    d = generate(20, 512, "color")
    assert iou(segment(d.rgb, d.face_box, "color").hair, d.hair) > 0.9
    d = generate(187, 512, "color")
    found = segment(d.rgb, d.face_box, "color").hair
    assert (found & ~d.hair).sum() < 0.6 * d.hair.sum()


def test_a_poster_behind_the_head_is_left_out():
    """Seed 19053: skin-coloured hair before an olive poster that reaches above the head, a
    colour near a shade of the hair's, so the hair grows into it (0.586 IoU); the poster, a piece
    with no seed and of no colour close to the band's, whose edges with the ground are the sides
    of its box, is left out. Seed 99's lower locks, of a box's shape too, start below the face's
    top and stay."""
    d = generate(19053, 512, "color")
    assert iou(segment(d.rgb, d.face_box, "color").hair, d.hair) > 0.75
    d = generate(99, 512, "color")
    assert iou(segment(d.rgb, d.face_box, "color").hair, d.hair) > 0.95


def test_a_band_from_side_to_side_is_told_from_tails_off_one_side():
    """What the hair would take from a shade of the ground: a band from the left edge to the
    right one is the ground behind the head; tails off one side and the bottom are hair, and so
    is a band broken by a drawn line."""
    from diffhair.fit.segment import _superpixels, side_to_side

    lab = np.zeros((64, 64, 3))
    lab[..., 0] = 60.0
    strokes = np.zeros((64, 64), bool)
    strokes[:, 30:34] = True  # a vertical line down the middle
    lab[strokes, 0] = 5.0
    labels, mean, pairs, on_line = _superpixels(lab, strokes)
    yy, xx = np.mgrid[:64, :64]

    def added(where):
        return np.bincount(labels[where], minlength=len(mean)) > 0.5 * np.bincount(labels.ravel())

    band = (yy >= 20) & (yy < 30)
    assert side_to_side(added(band), labels, pairs, np.zeros_like(on_line))
    assert not side_to_side(added(band), labels, pairs, on_line)  # the line cuts it
    tails = (xx < 12) | (yy > 52)
    assert not side_to_side(added(tails & (xx < 30)), labels, pairs, np.zeros_like(on_line))


@pytest.mark.parametrize("name, box", [("bob", (151, 145, 361, 355)), ("long", (161, 120, 351, 310)),
                                       ("swept", (150, 140, 330, 320))])
def test_line_art_hair_cut_by_the_top_edge_is_kept(name, box):
    """A close crop (a TV frame, a panel) cuts the crown at the drawing's top: its outline then
    stops at the edge, and before the edge was closed as a line the crown ran into the
    background there and went with it (IoU 0.45, 0.00 and 0.00 for these crops, 0.28 for the
    long hair cut at its very top)."""
    rgb, truth = _rgb(DRAWINGS / f"{name}.lines.png"), _truth(name)
    x0, y0, x1, y1 = box
    for cut in (0, int(0.15 * (y1 - y0))):  # at the hair's top, and a crop into the crown
        c = int(np.nonzero(truth.any(axis=1))[0][0]) + cut
        got = segment(rgb[c:], (x0, y0 - c, x1, y1 - c), "lines").hair
        assert iou(got, truth[c:]) > 0.95, (name, cut)


@pytest.mark.slow
def test_segments_generated_line_art():
    scores = [iou(segment(d.rgb, d.face_box, "lines").hair, d.hair)
              for d in (generate(s, 384, "lines") for s in (0, 2, 5))]
    assert np.mean(scores) > 0.88, scores  # 0.93 (0.80 before the rules round the face)


def test_finds_the_face_from_its_eyes():
    """Tilted faces included."""
    for seed in (0, 6, 20):  # 20 is tilted by 18 degrees
        d = generate(seed, 512, "color")
        face = find_face(d.rgb)
        assert face is not None and face.eyes is not None and box_iou(face.box, d.face_box) > 0.75, seed
        assert abs(face.tilt_deg - d.traits["tilt_deg"]) < 3


def _hair_alone(name: str) -> np.ndarray:
    """An example drawing with its face painted over in the paper's colour: a drawing with no face."""
    rgb = _rgb(DRAWINGS / f"{name}.png")
    paper = rgb[2, 2].copy()
    hair = ndimage.binary_dilation(_truth(name), iterations=4)
    rgb[~hair] = paper
    return rgb


@pytest.mark.parametrize("name, ext, box, least", [("bob", "png", BOB_BOX, 0.95),
                                                   ("long", "png", (161, 120, 351, 310), 0.9),
                                                   ("swept", "jpg", (150, 140, 330, 320), 0.9)])
def test_finds_a_face_drawn_without_eyes(name, ext, box, least):
    """The example drawings have no face features: the face is the skin-coloured region under the
    hair, upright, its width the widest row's, or where side locks hang over the cheeks (long,
    swept) the circle's through its jaw (0.96 and 0.97; 0.75 and 0.73 from the row; bob 0.96).
    A drawing of hair alone has none, nor a disc of the face's colour on the paper beside it (no
    hair over it)."""
    rgb = _rgb(DRAWINGS / f"{name}.{ext}")
    face = find_face(rgb)
    assert face is not None and face.eyes is None and face.tilt_deg == 0.0
    assert box_iou(face.box, box) > least, face.box
    if ext == "png":
        alone = _hair_alone(name)
        yy, xx = np.mgrid[:512, :512]
        alone[(yy - 90) ** 2 + (xx - 440) ** 2 < 45 ** 2] = rgb[int(face.box[3]) - 20, int(face.box[0] + face.box[2]) // 2]
        assert find_face(alone) is None


def test_a_hair_mass_of_the_skins_colours_over_a_featureless_face_is_not_the_face():
    """Tuning seed 31 of the flat kind: light red hair counts as skin, and its cap (fringe
    included) is a larger region than the face, as round and as solid. The hull of each is
    notched by the fringe's points: the face's at its top, the cap's at its bottom, between the
    points. Without that rule the cap was taken (box IoU 0.20)."""
    d = generate(31, 512, "flat")
    face = find_face(d.rgb)
    assert face is not None and face.eyes is None and box_iou(face.box, d.face_box) > 0.7, face


def test_specks_for_eyes_so_far_apart_are_no_eyes():
    """Flat tuning seeds 15 and 38: light hair, whose fringe spikes' tips a closing cuts off
    the hair, two holes side by side in the face with the outline's ink in them; seed 18: the
    knots where its outlines meet, blobs of no skin ringed by skin-coloured hair. Taken for eyes
    (boxes of IoU 0.77, 0.34 and 0.14); a pair's eyes are now at least EYE_AREA of their spacing
    squared (the generator's eyes 0.05 to 0.4, these under 0.022), and 15 and 38's faces are
    found as drawn without features."""
    for seed in (15, 18, 38):
        d = generate(seed, 512, "flat")
        face = find_face(d.rgb)
        assert face is None or face.eyes is None, (seed, face)
        assert seed == 18 or box_iou(face.box, d.face_box) > 0.75, (seed, face)


def test_a_featureless_face_is_looked_for_past_locks_larger_than_it():
    """Flat tuning seeds 22 (twin tails) and 33 (long hair) of the skin's colours: a tail, or the
    hair's lower half, is a larger region than the face and far taller than a face is; the face
    is looked for past it (no face was found in either)."""
    for seed in (22, 33):
        d = generate(seed, 512, "flat")
        face = find_face(d.rgb)
        assert face is not None and face.eyes is None and box_iou(face.box, d.face_box) > 0.65, (seed, face)


def test_finds_the_face_whose_eyes_the_fringe_meets_along_their_lash_lines():
    """Colour drawings whose fringe spikes run into an eye along its lash line (seeds 37, 70
    and 115; 37 is tilted by 21 degrees): no face was found in 37 and 115, and in 70 the pair
    taken was two specks in the background. The hair closed off between the spikes' roots, a
    pair of holes too, is not taken for eyes (seed 15: a wrong box where the face is not found)."""
    for seed in (37, 70, 115):
        d = generate(seed, 512, "color")
        face = find_face(d.rgb)
        assert face is not None and box_iou(face.box, d.face_box) > 0.8, seed
        assert abs(face.tilt_deg - d.traits["tilt_deg"]) < 3
    d = generate(15, 512, "color")
    face = find_face(d.rgb)
    assert face is None or box_iou(face.box, d.face_box) > 0.6


def test_finds_the_face_whose_eyes_run_into_a_spike_or_a_lock():
    """Eyes that a fringe spike's tip or a side lock runs into (tuning seeds 11, 13 and 98: no
    closing cuts them off the hair, and no face was found) are found as round blobs ringed by the
    face. A blob of skin-coloured hair ringed by it has no pupil, and is not an eye: seed 171,
    where such a pair gives a box on the twin tails' roots (IoU 0.26). Its face, one region with
    that hair (no line parts them), is found once the regions are cut along their colour edges,
    which is tried where no face is found otherwise. The spike over part of an eye moves its
    centre: the tilt is off by up to 5 degrees (0.1 - 4.8)."""
    for seed in (11, 13, 98, 171):
        d = generate(seed, 512, "color")
        face = find_face(d.rgb)
        assert face is not None and box_iou(face.box, d.face_box) > 0.8, seed
        assert abs(face.tilt_deg - d.traits["tilt_deg"]) < 6


def test_finds_the_face_on_a_ground_of_its_colours_and_behind_glasses():
    """Skin-coloured hair on a ground of the skin's colours (tuning seeds 149, 239 and 205), where
    hair, face and ground are one region of skin colours round three sides: the ground's regions
    are cut along their colour edges. Glasses whose arms run into the hair (205), and eyes that
    both a spike and a side lock run into, half their ring hair (39, 233): none was found."""
    for seed in (149, 239, 205, 39, 233):
        d = generate(seed, 512, "color")
        face = find_face(d.rgb)
        assert face is not None and box_iou(face.box, d.face_box) > 0.7, seed
        assert abs(face.tilt_deg - d.traits["tilt_deg"]) < 6


def test_a_colour_drawings_eyes_hold_a_pupil():
    """Holes of skin-coloured hair (the scallops of its highlight band, tuning seed 1) and specks
    of a wall's texture (107, 125, 165) make pairs of holes too, and were taken for the eyes
    (boxes of IoU 0.05 to 0.22): an eye holds a pupil darker than the face. A drawing whose only
    pairs are such (tuning seed 184: a box of IoU 0.23 before) finds no face, rather than a
    wrong one."""
    for seed in (1, 107, 125, 165):
        d = generate(seed, 512, "color")
        face = find_face(d.rgb)
        assert face is not None and box_iou(face.box, d.face_box) > 0.8, seed
        assert abs(face.tilt_deg - d.traits["tilt_deg"]) < 3, seed
    d = generate(184, 512, "color")
    face = find_face(d.rgb)  # nor a hand beside it, round and framed by a poster, for a face drawn without features
    assert face is None or box_iou(face.box, d.face_box) > 0.6


def test_finds_the_face_of_line_art_whose_eyes_are_open_rings():
    """Eyes drawn as rings open at the bottom leave holes of ink only; closed, they are found."""
    for seed in (1, 2, 5):
        d = generate(seed, 512, "lines")
        face = find_face(d.rgb, "lines")
        assert face is not None and box_iou(face.box, d.face_box) > 0.8, seed
        assert abs(face.tilt_deg - d.traits["tilt_deg"]) < 3
    assert find_face(_rgb(DRAWINGS / "bob.lines.png"), "lines") is None


def test_finds_the_face_of_line_art_behind_glasses_and_among_many_regions():
    """Round glasses whose lenses are over an eighth of the face each (seeds 8 and 20, the
    latter tilted by 19 degrees), and a face that is not among the drawing's six largest
    regions (seed 15: twin tails, a ribbon and a collar cut the rest into many): no face was
    found in any of them before."""
    for seed in (8, 15, 20):
        d = generate(seed, 512, "lines")
        face = find_face(d.rgb, "lines")
        assert face is not None and box_iou(face.box, d.face_box) > 0.8, seed
        assert abs(face.tilt_deg - d.traits["tilt_deg"]) < 3


def test_finds_the_face_of_line_art_whose_eyes_are_no_hole_of_it():
    """Eyes that are no hole of the face's region: rings the fringe's points meet, left open
    (tuning seeds 14, 107 and 109, the last two tilted by 19 and 3 degrees), and lenses the
    fringe touches (18, 39, 75, 116). They are found as blobs the ink encloses, where no face is
    found otherwise: in none of these was one found before. Pockets of the hair between side
    locks over the neck are enclosed too, but most of the face lies above them (seed 62: a box
    of IoU 0.14 without that rule)."""
    for seed in (14, 107, 109, 18, 39, 75, 116, 62):
        d = generate(seed, 512, "lines")
        face = find_face(d.rgb, "lines")
        assert face is not None and box_iou(face.box, d.face_box) > 0.7, seed
        assert abs(face.tilt_deg - d.traits["tilt_deg"]) < 3, seed


def _line_face(eye_radius: float, pupils: bool) -> np.ndarray:
    """Line art of a face: its outline, two eye rings, with or without a pupil in each."""
    from skimage.draw import disk, ellipse_perimeter

    ink = np.zeros((512, 512), bool)
    for r, c, a, b in ((270, 256, 120, 100), (250, 211, eye_radius, 1.3 * eye_radius),
                       (250, 301, eye_radius, 1.3 * eye_radius)):
        for t in (0, 1):  # 2 px lines
            ink[ellipse_perimeter(r, c, round(a) - t, round(b) - t, shape=ink.shape)] = True
    if pupils:
        for c in (211, 301):
            ink[disk((252, c), 0.45 * eye_radius, shape=ink.shape)] = True
    return np.repeat(np.where(ink, 0.0, 1.0)[..., None], 3, axis=2)


def test_line_art_eyes_hold_an_iris_and_are_an_eyes_size():
    """What reads as eyes in line art: two rings holding a pupil, large for their spacing. Empty
    rings (the gaps between fringe spikes) and rings far too small for their spacing are not.
    Nor are they taken by the last try (blobs the ink encloses): this face runs on 0.65 face
    widths below them, further than a chin lies."""
    face = find_face(_line_face(16, pupils=True), "lines")
    assert face is not None and abs(face.tilt_deg) < 1 and box_iou(face.box, (149, 151, 363, 363)) > 0.75, face
    assert find_face(_line_face(16, pupils=False), "lines") is None
    assert find_face(_line_face(4, pupils=True), "lines") is None


def test_eyes_far_wider_apart_than_their_region_is_wide_are_no_eyes():
    """Holes in long hair of the skin's colours (flat tuning seed 35), and the points of long.lines'
    side locks, make pairs of holes side by side, spaced for a face far wider than their region
    (1.6 times, in 35): taken for eyes, boxes of IoU 0.15 and 0.19."""
    d = generate(35, 512, "flat")
    face = find_face(d.rgb)
    assert face is None or box_iou(face.box, d.face_box) > 0.6, face
    face = find_face(_rgb(DRAWINGS / "long.lines.png"), "lines")
    assert face is None or box_iou(face.box, (161, 120, 351, 310)) > 0.6, face


def test_segment_cli_writes_the_mask_and_the_sheet(tmp_path, capsys):
    out, sheet = tmp_path / "mask.png", tmp_path / "sheet.png"
    assert main(["segment", str(DRAWINGS / "bob.png"), "--out", str(out), "--sheet", str(sheet),
                 "--head-box", ",".join(map(str, BOB_BOX))]) == 0
    said = capsys.readouterr().out
    assert "head box 151,145,361,355 (given)" in said and "boundary on strong edges" in said
    mask = _open(out)
    assert mask.mode == "L" and mask.size == (512, 512)
    assert iou(np.asarray(mask) > 127, _truth("bob")) > 0.97
    assert _open(sheet).size == (3 * 512 + 16, 512)
    # Without a box: the bob has no eyes, and its face is found as the region the hair frames.
    assert main(["segment", str(DRAWINGS / "bob.png"), "--out", str(out)]) == 0
    said = capsys.readouterr().out
    assert "drawn without eyes" in said and "(found)" in said
    assert iou(np.asarray(_open(out)) > 127, _truth("bob")) > 0.97
    # A drawing with no face: the default framing, with a warning.
    alone = tmp_path / "alone.png"
    Image.fromarray(np.rint(_hair_alone("bob") * 255).astype(np.uint8)).save(alone)
    assert main(["segment", str(alone), "--out", str(out)]) == 0
    said = capsys.readouterr().out
    assert "warning: no face found" in said and "(default)" in said


def test_segment_cli_finds_the_hair_of_the_off_centre_jpeg_without_a_box(tmp_path, capsys):
    """swept.jpg (640 x 480, the head off-centre): the default framing sat in the middle of the
    drawing and found hair IoU 0.52; from its face, found without eyes, 0.98."""
    out = tmp_path / "mask.png"
    assert main(["segment", str(DRAWINGS / "swept.jpg"), "--out", str(out)]) == 0
    assert "(found)" in capsys.readouterr().out
    assert iou(np.asarray(_open(out)) > 127, _truth("swept")) > 0.95


def test_segment_cli_finds_the_face_of_a_generated_drawing(tmp_path, capsys):
    d = generate(6, 512, "color")
    path = tmp_path / "d.png"
    Image.fromarray(np.rint(d.rgb * 255).astype(np.uint8)).save(path)
    assert main(["segment", str(path), "--out", str(tmp_path / "m.png")]) == 0
    said = capsys.readouterr().out
    assert "face found at" in said and "(found)" in said
    box = [float(v) for v in said.split("head box ")[1].split(" ")[0].split(",")]
    assert box_iou(box, d.face_box) > 0.75


def _layers_of_bob() -> tuple[list[tuple[str, np.ndarray]], np.ndarray, np.ndarray]:
    """bob.png as an artist keeps it: the face and background, the hair on its own layer (named
    in Japanese), a ribbon over the hair, the lines on top."""
    rgb = _rgb(DRAWINGS / "bob.png")
    hair = _truth("bob")
    ink = np.asarray(_open(DRAWINGS / "bob.lines.png").convert("L")) < 128
    ribbon = np.zeros_like(hair)
    ribbon[150:175, 300:340] = True
    alpha = lambda m: m[..., None].astype(float)  # noqa: E731
    return [
        ("background", np.dstack([rgb, np.ones(hair.shape)])),
        ("後ろ髪", np.dstack([rgb, alpha(hair)])),
        ("Hair clip", np.dstack([np.broadcast_to([0.9, 0.2, 0.3], rgb.shape), alpha(ribbon)])),
        ("線画", np.dstack([np.zeros_like(rgb), alpha(ink)])),
        ("sketch", np.dstack([np.zeros_like(rgb), np.ones(hair.shape)])),  # hidden
    ], hair & ~ribbon, ink


def test_reads_hair_from_openraster_layers(tmp_path):
    layers, visible_hair, ink = _layers_of_bob()
    path = tmp_path / "bob.ora"
    write_ora(path, layers, hidden=("sketch",))
    lay = read_layered(path)
    assert lay.hair_layers == ["後ろ髪"] and lay.line_layers == ["線画"]
    assert np.array_equal(lay.hair, visible_hair)  # the clip over the hair is not hair
    assert np.array_equal(lay.lines, ink)
    assert lay.rgb.shape == (512, 512, 3) and lay.rgb.mean() > 0.5  # the hidden black sheet is not drawn
    # --hair-layer names the hair instead: the clip as well.
    lay = read_layered(path, ["後ろ髪", "HAIR CLIP"])
    assert lay.hair.sum() > visible_hair.sum()


def _psd(path: Path, names=("Bangs", "face")) -> np.ndarray:
    from psd_tools import PSDImage
    from psd_tools.api.layers import PixelLayer

    psd = PSDImage.new("RGBA", (96, 80))
    hair = np.zeros((80, 96), bool)
    hair[10:50, 20:80] = True
    face = np.zeros((80, 96), bool)
    face[35:75, 30:70] = True
    for name, m, c in ((names[0], hair, (120, 60, 30)), (names[1], face, (250, 220, 200))):
        a = np.zeros((80, 96, 4), np.uint8)
        a[m] = c + (255,)
        PixelLayer.frompil(Image.fromarray(a, "RGBA"), psd, name=name)
    psd.save(path)
    return hair & ~face


def test_reads_hair_from_psd_layers(tmp_path):
    path = tmp_path / "d.psd"
    visible = _psd(path)
    lay = read_layered(path)
    assert lay.hair_layers == ["Bangs"] and np.array_equal(lay.hair, visible)
    assert np.allclose(lay.rgb[60, 50], np.array([250, 220, 200]) / 255, atol=0.02)  # the face is on top


def test_psd_groups_clipping_and_worn_things(tmp_path):
    """A hair group holds the base, a shade clipped to it (painted past the base: only what the
    base covers counts) and a hair clip (worn on the hair, not hair, whatever its group)."""
    from psd_tools import PSDImage
    from psd_tools.api.layers import Group, PixelLayer

    def layer(parent, name, mask, rgb):
        a = np.zeros((80, 96, 4), np.uint8)
        a[mask] = rgb + (255,)
        return PixelLayer.frompil(Image.fromarray(a, "RGBA"), parent, name=name)

    psd = PSDImage.new("RGBA", (96, 80))
    layer(psd, "paper", np.ones((80, 96), bool), (255, 255, 255))
    group = Group.new(psd, name="FrontHair")
    base = np.zeros((80, 96), bool)
    base[10:50, 20:80] = True
    layer(group, "base", base, (120, 60, 30))
    spill = np.zeros((80, 96), bool)
    spill[40:60, 10:90] = True
    layer(group, "shade", spill, (80, 40, 20)).clipping = True
    clip = np.zeros((80, 96), bool)
    clip[12:18, 60:70] = True
    layer(group, "HairClip", clip, (250, 0, 0))
    psd.save(tmp_path / "g.psd")
    lay = read_layered(tmp_path / "g.psd")
    assert lay.hair_layers == ["base", "shade"]
    assert np.array_equal(lay.hair, base & ~clip)


def test_a_layered_file_without_hair_names_is_segmented(tmp_path, capsys):
    layers, _, _ = _layers_of_bob()
    layers = [("Layer 2" if name == "後ろ髪" else name, rgba) for name, rgba in layers]
    path = tmp_path / "unnamed.ora"
    write_ora(path, layers, hidden=("sketch",))
    out = tmp_path / "m.png"
    assert main(["segment", str(path), "--out", str(out), "--head-box", ",".join(map(str, BOB_BOX))]) == 0
    said = capsys.readouterr().out
    assert "has no layer named for hair" in said and "hair: segmentation" in said
    assert iou(np.asarray(_open(out)) > 127, _truth("bob")) > 0.9


def test_drawings_over_the_working_side_keep_their_masks_at_full_size(tmp_path):
    """Worked on downscaled, a drawing's given box and mask are scaled with it, and the mask
    written back is at the drawing's size again (so it can be handed back with --hair-mask)."""
    from diffhair.fit.source import open_source, save_mask

    half = _truth("bob").copy()
    half[:, 256:] = False
    mask = tmp_path / "half.png"
    Image.fromarray(half.astype(np.uint8) * 255).save(mask)
    src = open_source(DRAWINGS / "bob.png", "color", BOB_BOX, mask, max_side=256, log=lambda *a: None)
    assert src.rgb.shape == (256, 256, 3) and src.full_size == (512, 512)
    assert np.allclose(src.head_box, np.array(BOB_BOX) / 2)
    assert src.hair.shape == (256, 256) and iou(src.hair, half[::2, ::2]) > 0.97
    save_mask(tmp_path / "back.png", src.hair, src.full_size)
    back = _open(tmp_path / "back.png")
    assert back.size == (512, 512) and iou(np.asarray(back) > 127, half) > 0.97


def test_bad_layered_files_and_masks_are_one_line_exit_2(tmp_path, capsys):
    psd = tmp_path / "d.psd"
    _psd(psd)
    corrupt = tmp_path / "corrupt.psd"
    corrupt.write_bytes(psd.read_bytes()[:200])
    _one_line_exit_2(capsys, ["segment", corrupt, "--out", tmp_path / "m.png"], "cannot read the PSD file")
    _one_line_exit_2(capsys, ["segment", psd, "--out", tmp_path / "m.png", "--hair-layer", "fringe"],
                     "no visible layer or group named 'fringe'")
    not_zip = tmp_path / "x.ora"
    not_zip.write_bytes(b"not a zip")
    _one_line_exit_2(capsys, ["segment", not_zip, "--out", tmp_path / "m.png"], "cannot read the OpenRaster file")
    _one_line_exit_2(capsys, ["segment", DRAWINGS / "bob.png", "--out", tmp_path / "m.png", "--hair-layer", "x"],
                     "has no layers")
    _one_line_exit_2(capsys, ["segment", DRAWINGS / "bob.png", "--out", tmp_path / "m.jpg"], "expected a .png")
    white = tmp_path / "white.png"
    Image.new("RGB", (128, 128), (255, 255, 255)).save(white)
    _one_line_exit_2(capsys, ["segment", white, "--out", tmp_path / "m.png"], "no hair found")
    # Line art narrower than the drawing's edge taken as a line (a traceback once).
    stripes = np.full((2, 40), 255, np.uint8)
    stripes[:, ::3] = 0
    Image.fromarray(stripes).save(tmp_path / "stripes.png")
    _one_line_exit_2(capsys, ["segment", tmp_path / "stripes.png", "--mode", "lines", "--out", tmp_path / "m.png"],
                     "no hair found")
    assert not (tmp_path / "m.png").exists()
    # Masks: another size, another mode, nothing white.
    bob = DRAWINGS / "bob.png"
    for name, img, needle in (("small.png", Image.new("L", (100, 100), 255), "the drawing is 512x512"),
                              ("rgb.png", Image.new("RGB", (512, 512), (255, 255, 255)), "mode RGB"),
                              ("black.png", Image.new("L", (512, 512), 0), "no white pixels")):
        img.save(tmp_path / name)
        _one_line_exit_2(capsys, ["fit", bob, "--out", tmp_path / "o", "--hair-mask", tmp_path / name], needle)


def _fit(*args) -> subprocess.CompletedProcess:
    """A small fit in a process of its own (the sizes of test_faults', so it shares their compiled
    programs through the session's cache)."""
    small = ["--template", "bob", "--steps", "3", "--size", "96", "--head-box", ",".join(map(str, BOB_BOX))]
    return subprocess.run([sys.executable, "-m", "diffhair.cli", "fit", *map(str, args), *small],
                          capture_output=True, text=True)


@pytest.mark.slow
def test_fit_takes_a_users_mask_and_a_layered_file(tmp_path):
    """End to end from the CLI: the mask handed in is the hair the fit starts from (written back
    as hair_mask.png and named in the report), and a layered file's hair layers likewise."""
    # A mask that is only the left half of the hair: the fit must take it, not find its own.
    half = _truth("bob").copy()
    half[:, 256:] = False
    mask = tmp_path / "half.png"
    Image.fromarray(half.astype(np.uint8) * 255).save(mask)
    out = tmp_path / "fit-mask"
    r = _fit(DRAWINGS / "bob.png", "--out", out, "--hair-mask", mask)
    assert r.returncode == 0, r.stderr
    assert np.array_equal(np.asarray(_open(out / "hair_mask.png")) > 127, half)
    rep = json.loads((out / "report.json").read_text())
    assert rep["segmentation"]["source"] == f"mask {mask}" and rep["head_box_source"] == "given"

    layers, visible_hair, _ = _layers_of_bob()
    ora = tmp_path / "bob.ora"
    write_ora(ora, layers, hidden=("sketch",))
    out = tmp_path / "fit-ora"
    r = _fit(ora, "--out", out)
    assert r.returncode == 0, r.stderr
    assert np.array_equal(np.asarray(_open(out / "hair_mask.png")) > 127, visible_hair)
    rep = json.loads((out / "report.json").read_text())
    assert rep["segmentation"]["source"] == "layers 後ろ髪"
    assert "hair: layers 後ろ髪" in r.stdout
