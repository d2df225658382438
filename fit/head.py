"""The head a fit stands on: the anime cranium, fitted from the face box and the hair mask.

The face box is the face, cheek to cheek with its bottom at the chin (SPEC 5); an anime skull is
larger than that face and rises well above it. The model's head sphere is the cranium: its image
is a disc whose bottom touches the chin, as large as the hair drawn round it allows. Along rays
fanning upwards from the disc's centre, the hair's farthest pixel must lie at least a shell of
hair (``SHELL`` radii) outside the disc on most rays (all but the lowest ``QUANTILE``: the gaps
between spikes and a ribbon or a cut-out do not shrink it, an ahoge or a spike does not grow it).
"""

from __future__ import annotations

import numpy as np

#: What stands under the fit's head: ``none``, the head alone; ``bust``, an anime neck and
#: shoulders (diffhair.body.bust) under the chin, so hair drawn cut off by the clothes can hang
#: behind them instead of being trimmed to the drawn edge; ``auto``, the bust where the drawing
#: shows one (:func:`drawn_bust`).
BODIES = ("none", "auto", "bust")
#: The bust is drawn where the hair covers less than this share of its image (below the head)...
BUST_HAIR = 0.25
#: ... and less than this share of the rest of it has the backdrop's colours (the border above
#: the face: a body drawn to the image's bottom edge takes the lower border's colours).
BUST_BACKDROP = 0.7
#: Lab distance within which a colour is the backdrop's.
BACKDROP_DE = 10.0

#: How a fit places the head sphere: ``face``, its image is the face box (upright); ``cranium``,
#: the anime skull fitted here, turned by the face's tilt.
HEADS = ("face", "cranium")
#: The cranium disc's radius, in face widths: searched between these (a round-headed chibi to a
#: tall anime skull); the smallest where the hair says nothing.
RADIUS_RANGE = (0.5, 0.8)
#: Hair lies at least this many radii outside the skull (its volume).
SHELL = 0.2
#: The share of rays that may stop short of the shell (between spikes, under a ribbon).
QUANTILE = 0.2
#: Rays from straight up to this many degrees either side.
FAN_DEG = 75.0


def fitted_body(style, target, body: str) -> tuple[tuple[float, ...], ...]:
    """The capsules under ``style``'s head for the fit of ``target`` (see :data:`BODIES`): the
    bust's proportions are in face widths, and the head sphere's image is the cranium box, so
    the face is the face box's share of the sphere's width."""
    if body == "none":
        return ()
    from diffhair.body import bust

    face_w = target.head_box[2] - target.head_box[0]
    sphere_w = target.cranium_box[2] - target.cranium_box[0]
    width = 2.0 * float(style.head_radius) * face_w / max(sphere_w, 1e-9)
    capsules = bust(style.head_center, float(style.head_radius), width)
    if body == "auto" and not drawn_bust(style, target, capsules):
        return ()
    return tuple(map(tuple, capsules))


def drawn_bust(style, target, capsules: np.ndarray) -> bool:
    """Whether the drawing shows a body where the bust ``capsules`` would be, seen as the fit
    sees the head: little of the bust's image below the head is hair (hair drawn there hangs in
    front of whatever is under it, or there is no body), and most of the rest is not the
    backdrop (a head drawn alone on its background). On the generated drawings of seeds 0 to 29
    (tuning) the hair took 0 to 12 % and the backdrop 0 to 40 %; on the example drawings, which
    draw no body, the backdrop took 98 to 100 %."""
    from skimage import color

    from diffhair.camera import head_camera
    from diffhair.fit.footprints import body_maps
    from diffhair.fit.portrait import border_ring
    from diffhair.fit.segment import main_colours

    w, h = target.size
    camera = head_camera(w, h, head_center=style.head_center, head_radius=style.head_radius,
                         head_box=target.cranium_box, roll_deg=target.tilt_deg)
    with_bust = np.asarray(body_maps(camera, style.head_center, style.head_radius, 1.0, capsules)[0]) > 0.5
    head = np.asarray(body_maps(camera, style.head_center, style.head_radius, 1.0)[0]) > 0.5
    region = with_bust & ~head
    hair = np.asarray(target.hair, bool)
    if region.sum() < 16 or hair[region].mean() >= BUST_HAIR:
        return False
    lab = color.rgb2lab(np.asarray(target.rgb, np.float64)[..., :3])
    above = border_ring(hair.shape)
    above[int(max(target.head_box[1], 0)):] = False
    backdrop = main_colours(lab[above & ~hair], 0.05)
    seen = lab[region & ~hair]
    if len(backdrop) == 0 or len(seen) == 0:
        return len(seen) > 0
    near = np.min(np.linalg.norm(seen[:, None] - backdrop[None], axis=-1), axis=1) < BACKDROP_DE
    return float(near.mean()) < BUST_BACKDROP


def cranium_box(face_box, hair: np.ndarray, tilt_deg: float = 0.0) -> tuple[float, float, float, float]:
    """The square box (pixels of ``hair``) that the cranium's image fills, from the face box
    ``(x0, y0, x1, y1)``, the hair mask and the face's tilt (clockwise, degrees): the disc sits
    on the chin along the tilted face's up direction."""
    x0, y0, x1, y1 = (float(v) for v in face_box)
    width = x1 - x0
    t = np.radians(tilt_deg)
    up = np.array([np.sin(t), -np.cos(t)])  # image x right, y down
    chin = np.array([0.5 * (x0 + x1), 0.5 * (y0 + y1)]) - 0.5 * width * up
    radius = _largest_radius(chin, up, width, np.asarray(hair, bool))
    cx, cy = chin + radius * up
    return (float(cx - radius), float(cy - radius), float(cx + radius), float(cy + radius))


def _largest_radius(chin: np.ndarray, up: np.ndarray, width: float, hair: np.ndarray) -> float:
    h, w = hair.shape
    lo, hi = RADIUS_RANGE
    phi = np.radians(np.linspace(-FAN_DEG, FAN_DEG, 31))
    c, s = np.cos(phi), np.sin(phi)
    fan = np.stack([c * up[0] - s * up[1], s * up[0] + c * up[1]], axis=1)  # ``up`` turned by phi
    t = np.arange(0.0, 2.5 * hi * width, 1.0)  # steps of one pixel along each ray
    best = lo * width
    for radius in np.linspace(lo, hi, 31) * width:
        pts = chin + radius * up + t[None, :, None] * fan[:, None, :]
        ix, iy = np.round(pts[..., 0]).astype(int), np.round(pts[..., 1]).astype(int)
        inside = (ix >= 0) & (ix < w) & (iy >= 0) & (iy < h)
        on = np.zeros(ix.shape, bool)
        on[inside] = hair[iy[inside], ix[inside]]
        reached = np.where(on.any(axis=1), (on * t[None, :]).max(axis=1), np.nan)
        if np.isnan(reached).mean() > 0.7:  # hardly any hair above the face: nothing to go by
            return best
        if np.nanquantile(reached, QUANTILE) >= (1.0 + SHELL) * radius:
            best = radius
    return float(best)
