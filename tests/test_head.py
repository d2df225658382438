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
