"""The anime cranium fitted from the face box and the hair (fit/head.py)."""

import numpy as np
import pytest
from PIL import Image

from diffhair.fit.drawings import generate
from diffhair.fit.head import RADIUS_RANGE, cranium_box

from .test_segment import DRAWINGS


def _radius(box):
    return 0.5 * (box[2] - box[0])


def test_the_cranium_sits_on_the_chin_inside_a_shell_of_hair():
    face = (100.0, 100.0, 200.0, 200.0)  # 100 px wide, chin at y = 200
    yy, xx = np.mgrid[0:400, 0:300]
    hair = (xx - 150) ** 2 + (yy - 130) ** 2 < 80**2  # hair round a centre 70 px above the chin
    box = cranium_box(face, hair)
    assert box[3] == 200.0 and 0.5 * (box[0] + box[2]) == 150.0 and box[2] - box[0] == box[3] - box[1]
    assert 62 <= _radius(box) <= 70  # inside the hair by about a fifth of its radius
    # Hair that rises higher makes a taller skull, up to the largest anime proportion.
    tall = (xx - 150) ** 2 + (yy - 100) ** 2 < 110**2
    assert _radius(cranium_box(face, tall)) == pytest.approx(RADIUS_RANGE[1] * 100)
    # No hair above the face: the smallest skull the face allows.
    assert _radius(cranium_box(face, yy > 150)) == pytest.approx(RADIUS_RANGE[0] * 100)


@pytest.mark.parametrize("name, box, head_radius", [("bob", (151, 145, 361, 355), 105),
                                                     ("long", (161, 120, 351, 310), 95),
                                                     ("swept", (150, 140, 330, 320), 90)])
def test_the_example_drawings_heads_are_found_from_their_hair(name, box, head_radius):
    """The SVG sources draw the head as a circle; the cranium found from the hair is within 15 % of it (their hair is thick)."""
    with Image.open(DRAWINGS / f"{name}.hair.png") as im:
        hair = np.asarray(im.convert("L")) > 127
    found = cranium_box(box, hair)
    assert abs(_radius(found) / head_radius - 1) < 0.15 and found[3] == box[3]


def test_generated_anime_heads_are_larger_than_their_faces():
    for seed in (0, 1, 4, 7):  # tuning seeds: bob, spiky, long, twin tails
        d = generate(seed, 384, "color")
        width = d.face_box[2] - d.face_box[0]
        r = _radius(cranium_box(d.face_box, d.hair)) / width
        assert 0.56 <= r <= 0.66, (seed, r)  # the hair's crown: 0.68 to 0.72 face widths round a centre above the face


def test_auto_puts_a_bust_where_the_drawing_shows_a_body_under_the_chin():
    """A generated drawing shows shoulders in clothes with the long hair cut off by them: a bust.
    The example drawings draw a head alone on its backdrop (long's hair hangs down over it): none.
    A drawing whose body is covered by hair hanging in front of it: none."""
    from diffhair import template
    from diffhair.fit.head import drawn_bust, fitted_body
    from diffhair.fit.target import prepare_target

    def decide(rgb, hair, box):
        target = prepare_target(rgb, "color", box, 128, hair=hair)
        style = template("long")
        return drawn_bust(style, target, np.array(fitted_body(style, target, "bust")))

    d = generate(5, 512, "color")
    assert d.traits["style"] == "long" and decide(d.rgb, d.hair, d.face_box)
    assert len(fitted_body(template("long"), prepare_target(d.rgb, "color", d.face_box, 128, hair=d.hair), "auto")) == 5
    covered = d.hair.copy()
    covered[int(d.face_box[3]):] = True  # hair over everything below the chin
    assert not decide(d.rgb, covered, d.face_box)
    for name, box in (("bob", (151, 145, 361, 355)), ("long", (161, 120, 351, 310))):
        rgb = np.asarray(Image.open(DRAWINGS / f"{name}.png").convert("RGB"), np.float64) / 255
        hair = np.asarray(Image.open(DRAWINGS / f"{name}.hair.png").convert("L")) > 127
        assert not decide(rgb, hair, box), name
