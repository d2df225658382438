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


def _scene():
    """The three-strand style in float64 at fitting sharpness, planned and ordered for its view
    (call under ``enable_x64``)."""
    layout, hair, shading = build(three_strands(), dtype=jnp.float64)
    camera = head_camera(SIZE, SIZE, dtype=jnp.float64)
    sharp = Sharpness.soft(jnp.float64)
    renderer = Renderer(layout, SIZE, SIZE)
    renderer(hair, shading, camera, sharp)
    return layout, hair, shading, camera, sharp, renderer, renderer.order(hair, camera)


@pytest.fixture(scope="module")
def setup():
    with enable_x64():
        layout, hair, shading, camera, sharp, renderer, order = _scene()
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


def test_a_sample_enters_its_highlight_group_smoothly():
    """Membership is soft at fitting sharpness: as the threshold falls past a sample's specular
    term, the sample joins its group with weight 0 and slope 0, so the highlight changes
    continuously (with a hard gate it jumped: the sample entered at half weight), and the
    threshold, shininess and weight pass finite differences where a sample is half in."""
    from diffhair.model import particles_jit
    from diffhair.render.shade import specular_term

    with enable_x64():
        layout, hair, shading, camera, sharp, renderer, order = _scene()
        parts = particles_jit(layout, hair)
        idx = layout.spec_index
        spec = np.asarray(specular_term(parts.normal[idx], parts.tangent[idx], shading.light_direction,
                                        ks=shading.ks, weight=shading.weight, shininess=shading.shininess))
        thr = float(shading.spec_threshold)
        soft = float(sharp.specular)
        # The unmarked sample nearest the threshold next to a marked one of its strand: it joins
        # that group as the threshold falls to it.
        marked = spec > thr
        strand = np.asarray(layout.spec_strand)
        beside = np.zeros_like(marked)
        beside[1:] |= marked[:-1] & (strand[1:] == strand[:-1])
        beside[:-1] |= marked[1:] & (strand[1:] == strand[:-1])
        below = np.where(~marked & beside & (strand >= 0), spec, -np.inf)
        k = int(np.argmax(below))
        assert np.isfinite(below[k]) and thr - spec[k] < 0.1
        w = jnp.asarray(np.random.default_rng(3).normal(size=(SIZE, SIZE)))
        render = jax.jit(render_layers, static_argnums=1)

        def loss(sh):
            return jnp.sum(render(layout, renderer.config, hair, sh, camera, sharp, order).highlight * w)

        def at(t):
            return eqx.tree_at(lambda s: s.spec_threshold, shading, jnp.asarray(t, jnp.float64))

        # Where a hard gate would take the sample in (the threshold at its term) and where the
        # soft membership starts (half the softness above): the highlight is continuous at both.
        for t0 in (spec[k], spec[k] + 0.5 * soft):
            assert abs(float(loss(at(t0 + 1e-7))) - float(loss(at(t0 - 1e-7)))) < 1e-4
        half_in = at(spec[k])  # the sample is half a member here
        for field in ("spec_threshold", "shininess", "weight"):
            def f(v, field=field):
                return loss(eqx.tree_at(lambda s: getattr(s, field), half_in, v))
            check_grads(f, (getattr(half_in, field),), order=1, modes=["rev"], eps=1e-6, atol=1e-4, rtol=1e-3)
