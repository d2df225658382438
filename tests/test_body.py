"""The body under the head (diffhair/body.py): the neck and shoulders' capsules as both renderers
cast them, against plain references, and as the animation collides with them."""

import jax
import numpy as np
import pytest

from diffhair import build, head_camera, template
from diffhair.animate import simulate
from diffhair.body import bust, cast, clearance
from diffhair.render.splat import Body

SIZE = 128


def _bust_style(name="long"):
    style = template(name)
    return style.replace(body=tuple(map(tuple, bust(style.head_center, style.head_radius))))


def _march(origin, rays, body, step=2e-3, far=20.0):
    """First ray parameter where the capsules' distance field turns negative: brute force."""
    t = np.arange(0.0, far, step)
    pts = origin + t[None, :, None] * rays[:, None, :]
    inside = (clearance(pts, body) < body[:, 6]).any(axis=-1)
    first = np.argmax(inside, axis=1)
    return np.where(inside.any(axis=1), t[first], np.inf)


def test_the_capsule_cast_is_the_first_hit_of_the_distance_field():
    body = bust((0.0, 0.0, 0.0), 1.0)
    rng = np.random.default_rng(0)
    eye = np.array([0.3, -1.0, 8.0])
    aim = np.concatenate([body[:, 0:3], body[:, 3:6]])[rng.integers(0, 2 * len(body), 300)]
    rays = aim + rng.normal(0.0, 0.8, aim.shape) - eye  # many hit, some graze, some miss
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    exact = cast(eye, rays, body).min(axis=1)
    marched = _march(eye, rays, body)
    assert np.isfinite(exact).sum() > 100 and (~np.isfinite(exact)).sum() > 20
    assert np.array_equal(np.isfinite(exact), np.isfinite(marched))
    hit = np.isfinite(exact)
    assert np.abs(exact[hit] - marched[hit]).max() <= 2e-3  # the marching step


def test_the_body_maps_see_the_nearest_of_head_neck_and_shoulders():
    style = _bust_style()
    body = np.array(style.body)
    camera = head_camera(SIZE, SIZE, head_center=style.head_center, head_radius=style.head_radius)
    cov, depth, normal = (np.asarray(a, np.float64) for a in jax.jit(Body.maps)(
        camera, style.head_center, style.head_radius, 1.0, body))
    rays, eye = np.asarray(camera.pixel_rays(), np.float64), np.asarray(camera.eye, np.float64)
    b = rays @ (eye - np.asarray(style.head_center))
    disc = b * b - (np.sum((eye - np.asarray(style.head_center)) ** 2) - style.head_radius ** 2)
    t = np.minimum(cast(eye, rays, body).min(axis=-1), np.where(disc >= 0, -b - np.sqrt(np.abs(disc)), np.inf))
    hit = np.isfinite(t)
    assert 0.2 < hit.mean() < 0.8  # the view holds the bust and the background beside it
    assert np.array_equal(cov > 0.5, hit)
    solid = hit & (cov > 0.99)
    want = t * (rays @ np.asarray(camera.rotation, np.float64)[2])
    np.testing.assert_allclose(depth[solid], want[solid], rtol=1e-4)
    np.testing.assert_allclose(np.linalg.norm(normal[solid], axis=-1), 1.0, atol=1e-3)
    # Without capsules the maps are the head sphere's alone: the neck below the chin is gone.
    head_only = np.asarray(jax.jit(Body.maps)(camera, style.head_center, style.head_radius, 1.0)[0]) > 0.5
    assert head_only.sum() < 0.5 * hit.sum() and not (head_only & ~hit).any()


@pytest.mark.parametrize("motion", ["nod", "turn"])
def test_animated_hair_stays_out_of_the_neck_and_shoulders(motion):
    """Hair swung against the shoulders stops at them (within the length constraint's slack),
    or, where the style itself puts it inside one, no deeper; the same hair without a body goes
    deep into where they would be."""
    deepest = {}
    for name, style in (("body", _bust_style()), ("none", template("long"))):
        capsules = bust(style.head_center, style.head_radius)
        worst, reach = 0.0, None
        for _, _, sim in simulate(style, motion, 16, warmup=False):
            if reach is None:  # how near the rest pose comes: allowed, as for the head
                reach = np.minimum(clearance(sim.rest_pose[:, 1:], capsules), capsules[:, 6])
            worst = max(worst, ((reach - clearance(sim.x[:, 1:], capsules)) / capsules[:, 6]).max())
        deepest[name] = worst
    assert deepest["body"] < 0.1
    assert deepest["none"] > 0.5


def test_a_model_carries_its_body_and_padding_keeps_it():
    from diffhair.model import pad_model

    style = _bust_style("bob")
    layout, hair, _ = build(style)
    assert layout.body.shape == (len(style.body), 7)
    padded, _ = pad_model(layout, hair, layout.n_strands + 3, hair.points.shape[1] + 2, layout.n_specular + 5)
    np.testing.assert_array_equal(padded.body, layout.body)
    assert build(template("bob"))[0].body.shape == (0, 7)
