"""Billboard splats of the hair (paper 3.1.1), their soft footprint, and the body (head sphere)
that occludes them (paper 3.2).

The paper draws each particle as a round screen-aligned billboard. Where neighbouring discs stop
overlapping (thin or tapering strands) a lock's outline becomes a chain of beads, and where they
are wide a strand reads as a string of round lumps. diffhair draws each particle as a *segment
splat* instead: the round-capped segment from the particle to the next one along its strand,
whose radius runs linearly from the one particle's to the other's. Consecutive segments share
their end discs, so a strand's footprint is the smooth envelope of its particles at any spacing
and width, tapering to the paper's point at the tip; a tip particle is a disc. Features are
interpolated along the segment (its axis coordinate t), so shading varies smoothly along a lock
instead of stepping from billboard to billboard (the paper's figure 10).
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Float, Int

from ..camera import Camera
from ..model import Particles
from ..constants import EXTRAPOLATE, FAR, FOOTPRINT_SLACK_PX, MIN_RADIUS_PX, NEAR
from .shade import smoothstep01

#: Segments shorter than this (pixels, squared) have no axis: their t is 0 (a disc).
_MIN_LENGTH2 = 1.0e-4


def project_segments(parts: Particles, nxt: Int[Array, "n"], camera: Camera,
                     aa_px) -> tuple[dict, Float[Array, "n 2"], Float[Array, "n 2"]]:
    """Screen-space segment splats, one per particle, from it to particle ``nxt`` (itself for a
    tip): start (x, y), axis (dx, dy), radius r and its change dr along the axis (pixels) and the
    camera depth z of the particle; and each splat's pixel bounding box (empty if either end is
    behind the eye)."""
    uv, z = camera.project(parts.position)
    r = jnp.maximum(0.5 * parts.width * camera.pixel_scale(z), MIN_RADIUS_PX)
    end = uv[nxt]
    d = end - uv
    items = {"x": uv[:, 0], "y": uv[:, 1], "dx": d[:, 0], "dy": d[:, 1], "r": r, "dr": r[nxt] - r, "z": z}
    # The footprint is exactly 0 from d^2 = rr^2 + r_mean aa on (see capsule_alpha).
    big = jnp.maximum(r, r[nxt])
    reach = (jnp.sqrt(big * big + big * aa_px) + FOOTPRINT_SLACK_PX)[:, None]
    in_front = ((z > NEAR) & (z[nxt] > NEAR))[:, None]
    lo = jnp.where(in_front, jnp.minimum(uv, end) - reach, FAR)
    hi = jnp.where(in_front, jnp.maximum(uv, end) + reach, -FAR)
    return items, lo, hi


def _capsule(item: dict, pix: dict):
    """Shared forward values of :func:`capsule_alpha` (also kept by its pullback)."""
    e = lambda k: item[k][..., None]  # noqa: E731
    px, py = pix["x"] - e("x"), pix["y"] - e("y")
    dx, dy = e("dx"), e("dy")
    len2 = dx * dx + dy * dy
    inv = jnp.where(len2 > _MIN_LENGTH2, 1.0 / jnp.maximum(len2, _MIN_LENGTH2), 0.0)
    t = (px * dx + py * dy) * inv
    u = jnp.clip(t, 0.0, 1.0)
    qx, qy = px - u * dx, py - u * dy
    d2 = qx * qx + qy * qy
    rr = e("r") + u * e("dr")
    # The edge is where d2 = rr^2: a smooth step in d2 whose width is aa pixels of radius at the
    # segment's mean radius (one reciprocal a splat, none a pixel).
    k = 1.0 / (2.0 * (e("r") + 0.5 * e("dr")) * pix["aa"])
    s = (rr * rr - d2) * k + 0.5
    v = (e("z") - pix["zbody"]) / pix["zsoft"] + 0.5
    return dict(px=px, py=py, dx=dx, dy=dy, inv=inv, t=t, u=u, qx=qx, qy=qy, d2=d2, rr=rr, k=k, s=s, v=v)


def capsule_alpha(item: dict, pix: dict) -> tuple[Float[Array, "*a p"], Float[Array, "*a p"]]:
    """Opacity of segment splats (item fields of shape (*a,)) over their tiles' pixels (pixel
    fields broadcasting to (*a, p)), and the pixels' axis coordinate t for interpolating
    features. A splat covers the pixels within r(u) of the point u of its segment nearest them
    (u = t clamped to [0, 1], the radius interpolated at u), with a smooth edge ``aa`` pixels
    wide and opacity ``opacity``, hidden where the body is in front of its particle (the paper's
    fragment-shader depth test, made soft)."""
    c = _capsule(item, pix)
    disc = smoothstep01(c["s"])
    behind = smoothstep01(c["v"])
    alpha = pix["opacity"] * disc * (1.0 - pix["body"] * behind)
    return alpha, jnp.clip(c["t"], -EXTRAPOLATE, 1.0 + EXTRAPOLATE)


def _step_and_slope(x):
    xc = jnp.clip(x, 0.0, 1.0)
    return xc * xc * (3.0 - 2.0 * xc), jnp.where((x > 0.0) & (x < 1.0), 6.0 * xc * (1.0 - xc), 0.0)


def _capsule_vjp(item: dict, pix: dict):
    """:func:`capsule_alpha` and its vector-Jacobian product written out, in the form
    ``jax.vjp`` returns: the compositor's backward pass calls it for every list slot, and the
    hand-written form is leaner than autodiff's."""
    c = _capsule(item, pix)
    e = lambda k: item[k][..., None]  # noqa: E731
    disc, d_disc = _step_and_slope(c["s"])
    behind, d_behind = _step_and_slope(c["v"])
    o, body, aa = pix["opacity"], pix["body"], pix["aa"]
    seen = 1.0 - body * behind
    alpha = o * disc * seen
    t = c["t"]
    t_feat = jnp.clip(t, -EXTRAPOLATE, 1.0 + EXTRAPOLATE)

    def back(cot):
        g_alpha, g_tf = cot
        rr, d2, u, k = c["rr"], c["d2"], c["u"], c["k"]
        gs = g_alpha * o * seen * d_disc
        g_rr = 2.0 * gs * k * rr
        g_d2 = -gs * k
        # s depends on r and dr through k too: dk/dr = -2 aa k^2, dk/d(dr) = -aa k^2.
        g_kr = -2.0 * aa * k * k * gs * (rr * rr - d2)
        g_t = (jnp.where((t > -EXTRAPOLATE) & (t < 1.0 + EXTRAPOLATE), g_tf, 0.0)
               + jnp.where((t > 0.0) & (t < 1.0), g_rr * e("dr"), 0.0))  # d2 is stationary in u there
        inv = c["inv"]
        g_px = 2.0 * g_d2 * c["qx"] + g_t * c["dx"] * inv
        g_py = 2.0 * g_d2 * c["qy"] + g_t * c["dy"] * inv
        grads = {
            "x": -jnp.sum(g_px, axis=-1),
            "y": -jnp.sum(g_py, axis=-1),
            "dx": jnp.sum(-2.0 * g_d2 * c["qx"] * u + g_t * (c["px"] - 2.0 * t * c["dx"]) * inv, axis=-1),
            "dy": jnp.sum(-2.0 * g_d2 * c["qy"] * u + g_t * (c["py"] - 2.0 * t * c["dy"]) * inv, axis=-1),
            "r": jnp.sum(g_rr + g_kr, axis=-1),
            "dr": jnp.sum(g_rr * u + 0.5 * g_kr, axis=-1),
            "z": jnp.sum(-g_alpha * o * disc * body * d_behind / pix["zsoft"], axis=-1),
        }
        return (grads,)

    return (alpha, t_feat), back


capsule_alpha.vjp = _capsule_vjp  # type: ignore[attr-defined]


class Body:
    """Per-pixel maps of the body: the head sphere and, where the style has one, the capsules of
    its neck and shoulders (:mod:`diffhair.body`). Soft coverage, camera depth and the unit
    normal of the nearest surface each pixel sees."""

    @staticmethod
    def maps(camera: Camera, center, radius, aa_px, capsules=None):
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
        if capsules is None or len(capsules) == 0:
            return coverage, depth, normal
        maps = [(coverage, depth, normal)] + [_capsule_maps(camera, rays, cap, aa_px)
                                              for cap in jnp.asarray(capsules, rays.dtype)]
        cov = jnp.stack([m[0] for m in maps])
        dep = jnp.stack([m[1] for m in maps])
        # The nearest surface a pixel mostly sees; where none covers half of it, the nearest.
        front = jnp.argmin(dep + jnp.where(cov >= 0.5, 0.0, FAR), axis=0)
        pick = lambda a: jnp.take_along_axis(a, front[None], axis=0)[0]  # noqa: E731
        normals = jnp.stack([m[2] for m in maps])
        return (jnp.max(cov, axis=0), pick(dep),
                jnp.stack([pick(normals[..., i]) for i in range(3)], axis=-1))


def _dot(rays, v):
    """``rays @ v`` written out (XLA on the CPU reduces a minor axis of 3 slowly)."""
    return rays[..., 0] * v[0] + rays[..., 1] * v[1] + rays[..., 2] * v[2]


def _capsule_maps(camera: Camera, rays, cap, aa_px):
    """One capsule (ends a, b, radius) through every pixel: the exact first hit (the cylinder,
    then the end spheres; diffhair.body.cast is the plain reference), and off it the ray's
    closest approach to the axis, which gives the anti-aliased coverage as for the sphere."""
    a, bb, r = cap[0:3], cap[3:6], cap[6]
    ab = bb - a
    oa = camera.eye - a
    ab2, baoa, oaoa = jnp.sum(ab * ab), jnp.sum(ab * oa), jnp.sum(oa * oa)
    bard, rdoa = _dot(rays, ab), _dot(rays, oa)
    # Closest approach: the axis point a + s ab nearest the ray's line.
    qa = ab2 - bard * bard
    s = jnp.clip((baoa - rdoa * bard) / jnp.maximum(qa, 1e-12), 0.0, 1.0)
    along = s * bard - rdoa  # the ray parameter of that point's foot
    miss = jnp.maximum(s * s * ab2 - 2.0 * s * baoa + oaoa - along * along, 0.0)
    closest = jnp.sqrt(miss + 1e-12)
    # The exact hit: the cylinder's side between the ends, else the nearer end sphere.
    qb = ab2 * rdoa - baoa * bard
    h = qb * qb - qa * (ab2 * oaoa - baoa * baoa - r * r * ab2)
    t_side = (-qb - jnp.sqrt(jnp.maximum(h, 0.0))) / jnp.maximum(qa, 1e-12)
    y = baoa + t_side * bard
    hit = jnp.where((h >= 0.0) & (qa > 1e-12) & (y > 0.0) & (y < ab2) & (t_side > 0.0), t_side, FAR)
    for end in (a, bb):
        oe = camera.eye - end
        pb = _dot(rays, oe)
        ph = pb * pb - (jnp.sum(oe * oe) - r * r)
        t_end = -pb - jnp.sqrt(jnp.maximum(ph, 0.0))
        hit = jnp.minimum(hit, jnp.where((ph >= 0.0) & (t_end > 0.0), t_end, FAR))
    t = jnp.where(hit < FAR, hit, along)
    depth = t * _dot(rays, camera.rotation[2])
    coverage = smoothstep01((r - closest) * camera.pixel_scale(depth) / aa_px + 0.5)
    point = camera.eye + t[..., None] * rays
    rel = point - a
    sp = jnp.clip(_dot(rel, ab) / ab2, 0.0, 1.0)
    return coverage, depth, (rel - sp[..., None] * ab) / r
