"""Finding the hair in a drawing (``diffhair segment``; the hair mask a fit starts from).

Hair is what grows from the top of the skull and frames the face. Whatever its colour and
shading, it covers the forehead, just above the face: that band is where the hair's colours are
learnt. From there the hair is grown over the drawing's regions:

    lines out (thin dark strokes: outlines, lashes, hatching) -> superpixels (SLIC) of the
    drawing without them -> seeds in the band above the face -> grow to neighbouring
    superpixels that continue the hair's colour (a small step from the one it grows from, and
    near one of the hair's colours up to its shading) -> holes of a hair colour filled
    (highlights) -> the grown hair cut into pieces along its lines and colour steps, and the
    pieces that are the clothes (at the chest, below the chin), the face (at the lower face,
    inside its box) or a poster behind the head (a box reaching above the face) taken out ->
    grown again where the hair runs on smoothly into a colour the border taught as the
    background's (airbrushed tails darkening off the drawing) -> line pixels given to the
    nearest region, so boundaries fall mid-line.

Line art has no colours: ``segment_lines.py`` finds its hair from the regions the lines enclose.
The places these priors read (the band, the chest, the border) are in ``portrait.py``.

A segmentation says how sure it is: the share of its boundary that lies on a strong edge of the
drawing (a boundary through flat colour was guessed, not seen).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage, sparse
from scipy.sparse import csgraph
from skimage import color, filters, morphology, segmentation, transform

from .metrics import boundary, iou
from .portrait import below_chin, below_face, border_ring, chest, face_box, lower_face, seed_band, under_chin_column
from .segment_lines import segment_lines
from .target import HAIR, HIGHLIGHT, _classify_color, _face_probe, _fill_from_regions, palette_clusters

#: Longer side the segmentation works at (masks are returned at the drawing's size).
WORK_SIDE = 256
#: A hair colour takes at least this share of the band.
MODEL_SHARE = 0.12
#: Growing: a superpixel continues the hair if its colour is within STEP of the one it grows
#: from and within MODEL of a hair colour (CIELAB, lightness weighted by L_WEIGHT: shading
#: changes lightness, a different thing changes hue or chroma).
STEP, MODEL, L_WEIGHT = 14.0, 22.0, 0.45
#: Hair cut off by an accessory is taken across a gap of up to JUMP of the face's width, and of
#: up to FAR_JUMP (a headset's ear cup) where it is of the hair's own colour, above the chin and
#: outside the face box.
JUMP, FAR_JUMP = 0.1, 0.35
ROUNDS = 1
#: A colour this close to one of the hair's (not to its shades) is the hair's own: below the face
#: (``portrait.below_face``) only those count as hair.
OWN_COLOUR = 6.0
#: Where the palette's hair and the grown hair overlap by this IoU, the drawing is flat cel and
#: the palette's (exact at the lines) is taken.
AGREE = 0.85
#: ... unless the palette's hair covers over PALETTE_FACE of the lower middle of the face
#: (``portrait.lower_face``, skin in a portrait): the face, which the palette took for hair in
#: two heads drawn alone (flat seeds 5095 and 5115).
PALETTE_FACE = 0.5
#: A boundary pixel is on an edge where the drawing's colour gradient exceeds this (Lab per px).
EDGE = 6.0
#: Cut into pieces along its lines and colour steps over this, the grown hair shows what other
#: things of the drawing (clothes, the face) it took.
CUT = 3.0
#: Grown hair on more than this share of the border ring is a background of the hair's shade.
BORDER_HAIR = 0.6
#: A border colour within RUN_OFF of the hair's colours (or of their shades, where it takes less
#: than SHADE_ON_BORDER of the border) is hair running off the drawing, not the background.
RUN_OFF, SHADE_ON_BORDER = 8.0, 0.1
#: No neck under the chin (a drawing of the head alone, as in docs/drawings): the column there
#: (``portrait.under_chin_column``) is of the hair's colours or their shades, or of the ground's
#: colours, in at least NECKLESS_HAIR of its pixels and of the face's in under NECKLESS_SKIN.
#: Within NECK_CLASS of a class's colour or shade counts. The generator's colour drawings, which
#: all draw a neck, have 17 % of the face's colours there and more (tuning seeds 0-119); its
#: heads alone over long hair 0 %.
NECKLESS_HAIR, NECKLESS_SKIN, NECK_CLASS = 0.9, 0.05, 10.0
#: With no neck, a shade of the hair (within NECK_CLASS) on the border is hair running off the
#: drawing however much of the border it takes, where under LOW_BORDER of it lies on the
#: border's upper half.
LOW_BORDER = 0.2
#: The grown hair runs on into a shade the border showed (``continued_shades``) where they meet
#: at MEET or more pairs of superpixels, and most of those pairs step by less than SMOOTH and
#: are not across a line.
SMOOTH, MEET = 5.0, 4
#: A poster behind the head (``posters``): a grown piece with no seed, at least POSTER_MIN of the
#: drawing, reaching above the face, at least POSTER_LOOSE of it of a colour only loosely the
#: hair's (not the band's own, and over POSTER_SHADE from its shades: the grown hair's colours
#: take a poster's in), and at least POSTER_SIDES of its boundary with what is not hair within
#: POSTER_TOL of the drawing's side of its box's sides, POSTER_SIDE of it on a horizontal side and
#: as much on a vertical one.
POSTER_MIN, POSTER_LOOSE, POSTER_SHADE, POSTER_SIDES, POSTER_TOL, POSTER_SIDE = 0.005, 0.8, 8.0, 0.85, 0.01, 0.15


@dataclass
class Segmentation:
    hair: np.ndarray  # (H, W) bool, the drawing's size
    head_box: tuple[float, float, float, float]
    confidence: float  # share of the hair boundary on a strong edge of the drawing
    seeds: np.ndarray  # (H, W) bool, where the hair's colours were learnt


def _weighted(lab: np.ndarray) -> np.ndarray:
    return lab * np.array([L_WEIGHT, 1.0, 1.0])


def thin_dark(lab: np.ndarray, radius: int) -> np.ndarray:
    """Thin dark strokes (lines, lashes, brows, hatching): darker by 12 or more than what a
    closing of ``radius`` leaves, and dark in absolute terms or against both sides."""
    L = lab[..., 0]
    closed = morphology.closing(L, morphology.disk(radius))
    return (closed - L > 12) & (L < 0.8 * closed)


def main_colours(pix: np.ndarray, share: float) -> np.ndarray:
    """Lab colours that take at least ``share`` of the pixels ``pix`` (N, 3)."""
    if len(pix) == 0:
        return np.zeros((0, 3))
    centres, index = palette_clusters(pix[:, None, :], merge=8.0, min_share=0.02)
    frac = np.bincount(index.ravel(), minlength=len(centres)) / len(pix)
    keep = frac >= min(share, frac.max())
    return centres[keep]


def shades(lab: np.ndarray) -> np.ndarray:
    """Each colour as cel shading draws it: darker (its RGB scaled down) and lighter (towards
    white), (N, S, 3) Lab samples."""
    rgb = color.lab2rgb(lab[None])[0]
    dark = np.linspace(0.5, 1.0, 6)[None, :, None] * rgb[:, None]
    light = rgb[:, None] + np.linspace(0.1, 0.45, 4)[None, :, None] * (1 - rgb[:, None])
    return color.rgb2lab(np.concatenate([dark, light], 1))


def class_distance(mean: np.ndarray, colours: np.ndarray, shaded: bool = True) -> np.ndarray:
    """Lightness-weighted distance of each colour in ``mean`` to the nearest shade of ``colours``
    (``shaded=False``: to the nearest of the colours themselves)."""
    if len(colours) == 0:
        return np.full(len(mean), np.inf)
    samples = _weighted(shades(colours).reshape(-1, 3) if shaded else colours)
    return np.min(np.linalg.norm(_weighted(mean)[:, None] - samples[None], axis=-1), axis=1)


def colour_classes(lab: np.ndarray, band: np.ndarray, box, border_hair: bool = True,
                   hair_below: bool = False) -> dict:
    """The hair's colours (the band's main colours that are not the face's), the face's (the
    cheeks' main colours) and the background's (the border's, except hair running off it; with
    ``hair_below``, every shade of the hair's that lies on the border's lower part is that)."""
    h, w = lab.shape[:2]
    ys, xs = _face_probe(box, h, w)
    face = main_colours(lab[ys, xs].reshape(-1, 3), 0.2)
    hair = main_colours(lab[band], MODEL_SHARE)
    not_face = class_distance(hair, face) > 5.0
    if not_face.any():
        hair = hair[not_face]
    ring = border_ring((h, w))
    on_border = lab[ring]
    back = main_colours(on_border, 0.05)
    if border_hair and len(back):
        # The hair's own colours on the border are hair running off the drawing, and so are
        # its shades where they take only a little of the border (a lock's shadow band).
        nearest = np.argmin(np.linalg.norm(on_border[:, None] - back[None], axis=-1), axis=1)
        counts = np.bincount(nearest, minlength=len(back))
        taken = counts / len(on_border)
        itself = class_distance(back, hair, shaded=False) < RUN_OFF
        shade = class_distance(back, hair) < RUN_OFF
        few = taken < SHADE_ON_BORDER
        if hair_below:  # as loose as the test that found the hair hanging there
            upper = np.nonzero(ring)[0] < h / 2  # each border pixel's row, in on_border's order
            low = np.bincount(nearest[upper], minlength=len(back)) < LOW_BORDER * np.maximum(counts, 1)
            shade |= low & (class_distance(back, hair) < NECK_CLASS)
            few |= low
        back = back[~itself & ~(shade & few)]
    return {"hair": hair, "face": face, "background": back}


def _superpixels(lab: np.ndarray, strokes: np.ndarray):
    """SLIC superpixels of a Lab image: labels, mean colours, adjacent pairs and, for each
    pair, the share of their boundary that runs along a stroke."""
    h, w = lab.shape[:2]
    labels = segmentation.slic(lab, n_segments=max(64, h * w // 30), compactness=8.0, start_label=0,
                               convert2lab=False, channel_axis=-1, enforce_connectivity=True)
    n = int(labels.max()) + 1
    count = np.bincount(labels.ravel(), minlength=n).astype(float)
    mean = np.stack([np.bincount(labels.ravel(), lab[..., k].ravel(), minlength=n) for k in range(3)], 1)
    mean /= np.maximum(count, 1)[:, None]
    a = np.concatenate([labels[:, :-1].ravel(), labels[:-1].ravel()])
    b = np.concatenate([labels[:, 1:].ravel(), labels[1:].ravel()])
    lined = np.concatenate([(strokes[:, :-1] | strokes[:, 1:]).ravel(), (strokes[:-1] | strokes[1:]).ravel()])
    cut = a != b
    lo, hi = np.minimum(a[cut], b[cut]), np.maximum(a[cut], b[cut])
    keys, inverse = np.unique(lo.astype(np.int64) * n + hi, return_inverse=True)
    on_line = np.bincount(inverse.ravel(), lined[cut].astype(float)) / np.bincount(inverse.ravel())
    return labels, mean, np.stack([keys // n, keys % n], 1), on_line


def pair_steps(mean: np.ndarray, pairs: np.ndarray) -> np.ndarray:
    """The lightness-weighted colour step between the superpixels of each adjacent pair."""
    wm = _weighted(mean)
    return np.linalg.norm(wm[pairs[:, 0]] - wm[pairs[:, 1]], axis=1)


def grow(mean: np.ndarray, pairs: np.ndarray, on_line: np.ndarray, seeds: np.ndarray, classes: dict) -> np.ndarray:
    """Superpixels reached from ``seeds`` through ones whose colour is nearest a shade of the
    hair's (and within MODEL of it): between neighbours by a small colour step (under STEP), or
    across a line."""
    n = len(mean)
    candidate = hair_like(mean, classes) & classes.get("allowed", True)
    step = pair_steps(mean, pairs)
    neighbours = [[] for _ in range(n)]
    for a, b in pairs[(step < STEP) | (on_line > 0.5)]:
        neighbours[a].append(b)
        neighbours[b].append(a)
    hair = seeds & candidate
    todo = list(np.nonzero(hair)[0])
    while todo:
        a = todo.pop()
        for b in neighbours[a]:
            if not hair[b] and candidate[b]:
                hair[b] = True
                todo.append(b)
    return hair


def hair_like(mean: np.ndarray, classes: dict) -> np.ndarray:
    """Colours nearer a shade of the hair's than of the face's or the background's, and within
    MODEL of it."""
    d_hair = class_distance(mean, classes["hair"])
    other = np.minimum(class_distance(mean, classes["face"]), class_distance(mean, classes["background"]))
    return (d_hair < MODEL) & (d_hair < other)


def _segment_color(rgb: np.ndarray, box):
    h, w = rgb.shape[:2]
    lab = color.rgb2lab(filters.gaussian(rgb, sigma=0.7, channel_axis=-1))
    strokes = thin_dark(lab, 2)
    clean = _fill_from_regions(lab, strokes)
    band = seed_band(box, (h, w))
    labels, mean, pairs, on_line = _superpixels(clean, strokes)
    n = len(mean)
    count = np.bincount(labels.ravel(), minlength=n)

    def share(where):
        return np.bincount(labels[where].ravel(), minlength=n) / np.maximum(count, 1)

    shape = (h, w)
    learnt = colour_classes(clean, band & ~strokes, box)
    # A head drawn alone, its hair or the ground under the chin where a neck would be: no body
    # is looked for there, and the hair's shades on the border's lower part are the hair's own.
    body = not head_drawn_alone(clean[under_chin_column(box, shape) & ~strokes], learnt)
    if not body:
        learnt = colour_classes(clean, band & ~strokes, box, hair_below=True)
    off_body = share(below_face(box, shape)) < 0.5 if body else np.ones(n, bool)
    seeds = share(band) > 0.5
    at_chest, under_chin = share(chest(box, shape)) > 0.3, share(below_chin(box, shape))
    at_lower_face, in_face_box = share(lower_face(box, shape)) > 0.5, share(face_box(box, shape))
    # The clothes: the drawing's pieces (not only the grown hair's: a collar the hair grows into
    # at the shoulder need not grow as far as the chest) that reach the chest and lie all but
    # wholly below the chin. They do not depend on what grows, so they are found once. A head
    # drawn alone has none.
    clothes = not_hair(pieces(pairs, on_line, mean, np.ones(n, bool)), count, at_chest if body else np.zeros(n, bool),
                       under_chin, 0.95)

    def own_colour(classes):
        return class_distance(mean, classes["hair"], shaded=False) < OWN_COLOUR

    def grown(classes):
        # Below the face only the hair's own colours (hair behind the neck), not its shades: a
        # dark collar is a shade of black hair.
        classes["allowed"] = off_body | own_colour(classes)
        hair = grow(mean, pairs, on_line, seeds, classes)
        f = box[2] - box[0]
        gap, far_gap = max(2, round(JUMP * f)), max(2, round(FAR_JUMP * f))
        for _ in range(ROUNDS):
            # The hair's colours as grown so far (shades the band did not show, the shadow of
            # the hair behind the neck), and hair an accessory (a headset, a ribbon) cuts off:
            # hair-coloured regions just across a gap, and ones of its own colour further on
            # (not the eyes, not the clothes).
            more = main_colours(clean[hair[labels] & ~strokes], MODEL_SHARE / 2)
            classes["hair"] = np.concatenate([classes["hair"], more])
            own = own_colour(classes)
            classes["allowed"] = off_body | own
            near = share(ndimage.binary_dilation(hair[labels], iterations=gap)) > 0
            far = share(ndimage.binary_dilation(hair[labels], iterations=far_gap)) > 0
            far &= own & (under_chin < 0.5) & (in_face_box < 0.5)
            hair = grow(mean, pairs, on_line, hair | near | far, classes)
        # Enclosed by hair and of a hair colour: a highlight the growing stepped round (a clip,
        # a ribbon or a face framed by hair is not of a hair colour).
        holes = ndimage.binary_fill_holes(hair[labels]) & ~hair[labels]
        hair |= (share(holes) > 0.5) & hair_like(mean, classes) & classes["allowed"]
        # The face: the hair's pieces that reach the lower middle of the face and lie mostly
        # in its box (hair of the skin's colour grows into it by small steps).
        piece = pieces(pairs, on_line, mean, hair)
        face = not_hair(piece, count, at_lower_face, in_face_box, 0.6)
        # A poster behind the head: its colour only loosely a shade of the hair's.
        loose = (class_distance(mean, learnt["hair"]) > POSTER_SHADE) & ~own_colour(learnt)
        return hair & ~clothes & ~face & ~posters(piece, labels, hair, seeds, loose, count, box[1])

    classes = dict(learnt)  # growing adds to the hair's colours
    hair = grown(classes)
    continued = continued_shades(mean, pairs, on_line, hair, classes)
    if continued.any():
        # Grown afresh from the band's colours, with those shades no longer the background's.
        run_on_classes = dict(learnt, background=learnt["background"][~continued])
        run_on = grown(run_on_classes)
        # Hair runs off one side of the drawing, or the bottom; what it would add that runs off
        # both sides at once is a band of the ground (a gradient of the hair's shade behind the
        # head). Only what it adds is looked at: hair running off both sides (long hair, twin
        # tails) is not refused, and neither is a band the head cuts in two.
        if not side_to_side(run_on & ~hair, labels, pairs, on_line):
            classes, hair = run_on_classes, run_on
    if hair[labels][border_ring(shape)].mean() > BORDER_HAIR:
        # Hair round most of the border is a background of a shade of the hair's colour (black
        # hair on a dark ground) that the background's colours left out as hair running off
        # the drawing: grown again with the border's colours kept as the background's.
        classes = colour_classes(clean, band & ~strokes, box, border_hair=False)
        hair = grown(classes)
    return hair[labels], band, classes, classes["allowed"][labels]


def head_drawn_alone(column: np.ndarray, classes: dict) -> bool:
    """Whether the column under the chin (its pixels' Lab colours) shows no neck, only the hair
    (long hair hanging behind the head) or the ground (twin tails beside it): a head drawn
    alone."""
    if not len(column):
        return False
    hair = class_distance(column, classes["hair"]) < NECK_CLASS
    # Paper is near the lightest shades of the face: it is the ground where nearer the ground.
    d_ground = class_distance(column, classes["background"], shaded=False)
    d_face = class_distance(column, classes["face"])
    skin = float(np.mean((d_face < NECK_CLASS) & (d_face < d_ground)))
    return float(np.mean(hair | (d_ground < NECK_CLASS))) >= NECKLESS_HAIR and skin < NECKLESS_SKIN


def continued_shades(mean, pairs, on_line, hair, classes) -> np.ndarray:
    """Which background colours are hair after all: shades of the hair's colours (within
    RUN_OFF) that the grown ``hair`` runs on into smoothly (by steps under SMOOTH, not across
    a line) along most of the pairs where they meet (at least MEET). Airbrushed twin tails
    darken towards the drawing's edges, so their shade takes much of the border and was
    learnt as the background's; a background of a shade of the hair meets it at an outline
    or a step."""
    back = classes["background"]
    out = np.zeros(len(back), bool)
    if not len(back):
        return out
    d_back = np.linalg.norm(_weighted(mean)[:, None] - _weighted(back)[None], axis=-1)
    nearest, d_hair, step = np.argmin(d_back, 1), class_distance(mean, classes["hair"]), pair_steps(mean, pairs)
    for j in np.nonzero(class_distance(back, classes["hair"]) < RUN_OFF)[0]:
        region = (nearest == j) & ~hair & (d_back[:, j] < d_hair)
        meet = (hair[pairs[:, 0]] & region[pairs[:, 1]]) | (hair[pairs[:, 1]] & region[pairs[:, 0]])
        if meet.sum() >= MEET:
            out[j] = (meet & (step < SMOOTH) & (on_line <= 0.5)).sum() > 0.5 * meet.sum()
    return out


def side_to_side(added: np.ndarray, labels: np.ndarray, pairs, on_line) -> bool:
    """Whether a connected part of the superpixels ``added`` (not across a line) reaches both
    the left and the right edge of the drawing."""
    part = pieces(pairs, on_line, np.zeros((len(added), 3)), added)
    left, right = np.unique(labels[:, 0]), np.unique(labels[:, -1])
    return len(np.intersect1d(part[left][added[left]], part[right][added[right]])) > 0


def pieces(pairs, on_line, mean, hair) -> np.ndarray:
    """The grown hair cut along its drawn lines and its colour steps over CUT: each hair
    superpixel's piece (-1 off the hair). Hair is cut into locks and shading bands; a piece
    that another thing of the drawing took is cut off from the hair there."""
    inside = hair[pairs[:, 0]] & hair[pairs[:, 1]] & (pair_steps(mean, pairs) < CUT) & (on_line <= 0.5)
    n = len(mean)
    graph = sparse.coo_matrix((np.ones(inside.sum()), (pairs[inside, 0], pairs[inside, 1])), shape=(n, n))
    return np.where(hair, csgraph.connected_components(graph, directed=False)[1], -1)


def posters(piece, labels, hair, seeds, loose, count, face_top: float) -> np.ndarray:
    """Superpixels of the pieces that are a poster behind the head: no seed in them, mostly of
    a colour only ``loose``ly the hair's, and nearly all of their boundary with what is not hair
    on the sides of their bounding box (a rectangle, the hair in front of a part of it), on a
    horizontal and on a vertical side."""
    out = np.zeros(len(piece), bool)
    px = piece[labels]
    near_others = ndimage.binary_dilation(~hair[labels])
    h, w = labels.shape
    tol = max(1, round(POSTER_TOL * max(h, w)))
    for p in np.unique(piece[piece >= 0]):
        members = piece == p
        if (members & seeds).any() or (count * (members & loose)).sum() < POSTER_LOOSE * (count * members).sum():
            continue
        mask = px == p
        ys, xs = np.nonzero(mask)
        if len(ys) < POSTER_MIN * h * w or ys.min() > face_top:  # a poster reaches above the face
            continue
        ey, ex = np.nonzero(mask & near_others)
        if len(ey) == 0:
            continue
        on_h = (np.abs(ey - ys.min()) <= tol) | (np.abs(ey - ys.max()) <= tol)
        on_v = (np.abs(ex - xs.min()) <= tol) | (np.abs(ex - xs.max()) <= tol)
        if (on_h | on_v).mean() >= POSTER_SIDES and min(on_h.mean(), on_v.mean()) >= POSTER_SIDE:
            out |= members
    return out


def not_hair(piece, count, touching, inside, most: float) -> np.ndarray:
    """Superpixels of the pieces that reach the superpixels ``touching`` and have more than
    ``most`` of their area in ``inside`` (per superpixel, the share of it there)."""
    out = np.zeros(len(piece), bool)
    for p in np.unique(piece[touching & (piece >= 0)]):
        members = piece == p
        if (inside[members] * count[members]).sum() > most * count[members].sum():
            out |= members
    return out


def refine_rim(mask: np.ndarray, rgb: np.ndarray, classes: dict, allowed: np.ndarray, width: int) -> np.ndarray:
    """Superpixels are coarse at the boundary: within ``width`` pixels of it each pixel goes by
    its own colour, and a line's pixels (with their anti-aliased fringe) by the nearest pixel
    off the line, so the boundary runs mid-line."""
    lab = color.rgb2lab(filters.gaussian(rgb, sigma=0.7, channel_axis=-1))
    rim = ndimage.binary_dilation(mask, iterations=width) & ~ndimage.binary_erosion(mask, iterations=width)
    lined = rim & ndimage.binary_dilation(thin_dark(lab, max(2, width)))
    own = rim & ~lined
    mask = mask.copy()
    mask[own] = hair_like(lab[own], classes) & allowed[own]
    mask = ndimage.binary_opening(mask, iterations=1) | (mask & ~rim)
    return _fill_from_regions(mask, lined)


def boundary_confidence(hair: np.ndarray, rgb: np.ndarray) -> float:
    """Share of the hair mask's boundary within a pixel of a strong colour edge."""
    edge = boundary(hair)
    edge[0] = edge[-1] = edge[:, 0] = edge[:, -1] = False  # hair running off the drawing shows no edge there
    if not edge.any():
        return 0.0
    lab = color.rgb2lab(rgb)
    grad = np.sqrt(sum(filters.sobel(lab[..., k]) ** 2 for k in range(3)))
    strong = ndimage.binary_dilation(grad > EDGE, iterations=1)
    return float(strong[edge].mean())


def flat_hair(rgb: np.ndarray, head_box) -> np.ndarray:
    """The hair of a flat cel drawing by its palette (``target._classify_color``): exact to the
    line's middle where the drawing is a few flat colours, lost on anything else."""
    labels, _, _ = _classify_color(rgb, head_box)
    return (labels == HAIR) | (labels == HIGHLIGHT)


def palette_takes_the_face(flat: np.ndarray, head_box) -> bool:
    """Whether the palette's hair ``flat`` covers most of the lower middle of the face."""
    face = lower_face(head_box, flat.shape)
    return bool(face.any() and flat[face].mean() > PALETTE_FACE)


def segment(rgb: np.ndarray, head_box, mode: str = "color") -> Segmentation:
    """The hair of a drawing (float RGB) with its face box in pixels (see ``face.find_face``
    when there is none)."""
    h, w = rgb.shape[:2]
    # Line art keeps its resolution: downscaled, thin lines break and regions run together.
    k = 1.0 if mode == "lines" else min(1.0, WORK_SIDE / max(h, w))
    sh, sw = max(16, round(h * k)), max(16, round(w * k))
    small = transform.resize(rgb, (sh, sw, 3), order=1, anti_aliasing=True) if k < 1 else rgb
    box = tuple(float(v) * k for v in head_box)
    up = (lambda m: transform.resize(m.astype(float), (h, w), order=0) > 0.5) if k < 1 else (lambda m: m)
    if mode == "color":
        hair, band, classes, allowed = _segment_color(small, box)
        hair = refine_rim(up(hair), rgb, classes, up(allowed), max(2, round(2 / k)))
        flat = flat_hair(rgb, head_box)
        if iou(flat, hair) > AGREE and not palette_takes_the_face(flat, head_box):
            hair = flat
    else:
        hair, band = segment_lines(small, box)
    return Segmentation(hair, tuple(float(v) for v in head_box), boundary_confidence(hair, rgb), up(band))
