"""Projection of particles to round billboard splats, their soft footprint, and the body (head
sphere) that occludes them (paper 3.1.1 and 3.2)."""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Float

from ..camera import Camera
from ..model import Particles
from .shade import smoothstep01

#: Where the head is absent, its depth reads as this (camera units).
FAR = 1.0e6


def project_splats(parts: Particles, camera: Camera, opacity, aa_px) -> tuple[dict, Float[Array, "n 2"], Float[Array, "n 2"]]:
    """Screen-space splats: centre (x, y), radius r in pixels, camera depth z, opacity o; and
    each splat's pixel bounding box (empty behind the camera)."""
    uv, z = camera.project(parts.position)
    r = jnp.maximum(0.5 * parts.width * camera.pixel_scale(z), 1e-3)
    items = {"x": uv[:, 0], "y": uv[:, 1], "r": r, "z": z, "o": jnp.broadcast_to(opacity, r.shape)}
    # The footprint is exactly 0 from d^2 = r^2 + r aa on (see disc_alpha).
    reach = (jnp.sqrt(r * r + r * aa_px) + 0.01)[:, None]
    in_front = (z > 1e-3)[:, None]
    lo = jnp.where(in_front, uv - reach, FAR)
    hi = jnp.where(in_front, uv + reach, -FAR)
    return items, lo, hi


def disc_alpha(item: dict, pix: dict) -> Float[Array, "a p"]:
    """Opacity of one splat per tile over the tile's pixels: a disc of radius r with a smooth
    edge ``aa`` pixels wide, hidden where the body is in front of the particle's centre depth
    (the paper's fragment-shader depth test, made soft)."""
    dx = pix["x"] - item["x"][:, None]
    dy = pix["y"] - item["y"][:, None]
    r = item["r"][:, None]
    d2 = dx * dx + dy * dy
    disc = smoothstep01((r * r - d2) / (2.0 * r * pix["aa"]) + 0.5)
    behind = smoothstep01((item["z"][:, None] - pix["zbody"]) / pix["zsoft"] + 0.5)
    return item["o"][:, None] * disc * (1.0 - pix["body"] * behind)


def _disc_alpha_pullback(item: dict, pix: dict, g: Float[Array, "a p"]):
    """disc_alpha and its vector-Jacobian product written out: the compositor's backward pass
    calls this for every list slot, and the hand-written form is leaner than autodiff's."""
    dx = pix["x"] - item["x"][:, None]
    dy = pix["y"] - item["y"][:, None]
    r = item["r"][:, None]
    o = item["o"][:, None]
    d2 = dx * dx + dy * dy
    u = (r * r - d2) / (2.0 * r * pix["aa"]) + 0.5
    uc = jnp.clip(u, 0.0, 1.0)
    disc = uc * uc * (3.0 - 2.0 * uc)
    d_disc = jnp.where((u > 0.0) & (u < 1.0), 6.0 * uc * (1.0 - uc), 0.0)
    v = (item["z"][:, None] - pix["zbody"]) / pix["zsoft"] + 0.5
    vc = jnp.clip(v, 0.0, 1.0)
    behind = vc * vc * (3.0 - 2.0 * vc)
    d_behind = jnp.where((v > 0.0) & (v < 1.0), 6.0 * vc * (1.0 - vc), 0.0)
    seen = 1.0 - pix["body"] * behind
    alpha = o * disc * seen
    radial = g * o * seen * d_disc / (r * pix["aa"])  # d alpha / d u, times du/d(centre) scale
    grads = {
        "x": jnp.sum(radial * dx, axis=1),
        "y": jnp.sum(radial * dy, axis=1),
        "r": jnp.sum(radial * (r * r + d2) / (2.0 * r), axis=1),
        "z": jnp.sum(-g * o * disc * pix["body"] * d_behind / pix["zsoft"], axis=1),
        "o": jnp.sum(g * disc * seen, axis=1),
    }
    return alpha, grads


disc_alpha.pullback = _disc_alpha_pullback  # type: ignore[attr-defined]


class Body:
    """Per-pixel maps of the head sphere: soft coverage, camera depth and the unit normal."""

    @staticmethod
    def maps(camera: Camera, center, radius, aa_px):
        rays = camera.pixel_rays()  # (h, w, 3)
        c = jnp.asarray(center, rays.dtype)
        oc = camera.eye - c
        b = rays @ oc
        miss = jnp.maximum(jnp.sum(oc * oc) - b * b, 0.0)  # squared closest approach to the centre
        closest = jnp.sqrt(miss + 1e-12)
        t = -b - jnp.sqrt(jnp.maximum(radius * radius - miss, 0.0))
        point = camera.eye + t[..., None] * rays
        depth = t * (rays @ camera.rotation[2])
        scale = camera.pixel_scale(depth)
        coverage = smoothstep01((radius - closest) * scale / aa_px + 0.5)
        normal = (point - c) / radius
        return coverage, depth, normal
