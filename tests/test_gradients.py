"""Gradients of the full render against finite differences, in float64."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax import enable_x64
from jax.test_util import check_grads

from diffhair import build, head_camera
from diffhair.render import Renderer, Sharpness, render_layers

from .test_highlight import three_strands

SIZE = 40


@pytest.fixture(scope="module")
def setup():
    with enable_x64():
        layout, hair, shading = build(three_strands(), dtype=jnp.float64)
        camera = head_camera(SIZE, SIZE, dtype=jnp.float64)
        sharp = Sharpness.soft(jnp.float64)
        renderer = Renderer(layout, SIZE, SIZE)
        renderer(hair, shading, camera, sharp)
        order = renderer.order(hair, camera)
        rng = np.random.default_rng(0)
        w = {k: jnp.asarray(rng.normal(size=(SIZE, SIZE) + extra)) for k, extra in
             (("composite", (4,)), ("highlight", ()), ("outline", ()))}
        render = jax.jit(render_layers, static_argnums=1)

        def loss(hair_, shading_):
            L = render(layout, renderer.config, hair_, shading_, camera, sharp, order)
            return (jnp.sum(L.composite * w["composite"]) + 3.0 * jnp.sum(L.highlight * w["highlight"])
                    + jnp.sum(L.outline * w["outline"]))

        yield dict(layout=layout, hair=hair, shading=shading, loss=loss)


def _check(fn, x):
    with enable_x64():
        check_grads(fn, (x,), order=1, modes=["rev"], eps=1e-6, atol=1e-4, rtol=1e-3)


def test_gradient_control_points(setup):
    s = setup
    assert s["hair"].points.dtype == jnp.float64
    _check(lambda p: s["loss"](eqx.tree_at(lambda h: h.points, s["hair"], p), s["shading"]), s["hair"].points)


def test_gradient_widths(setup):
    s = setup
    _check(lambda w: s["loss"](eqx.tree_at(lambda h: h.widths, s["hair"], w), s["shading"]), s["hair"].widths)


@pytest.mark.parametrize("field", ["weight", "shininess", "spec_threshold"])
def test_gradient_highlight_parameters(setup, field):
    s = setup
    x = getattr(s["shading"], field)

    def f(v):
        return s["loss"](s["hair"], eqx.tree_at(lambda sh: getattr(sh, field), s["shading"], v))

    with enable_x64():
        g = jax.grad(f)(x)
    assert abs(float(g)) > 1e-6  # the highlight really depends on it
    _check(f, x)
