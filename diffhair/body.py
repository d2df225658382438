"""The body under the head: a neck and shoulders, as capsules, so that long hair can hang behind
or in front of them.

A capsule is a segment swept by a sphere: the simplest solid a ray can be cast against exactly
(in the JAX renderer's :class:`~diffhair.render.splat.Body` maps and in GL's ``head.glsl``) and
a particle pushed out of (the animation's collisions). Each is stored as seven numbers, the two
ends and the radius, in world units (head radii).

:func:`bust` places an anime bust under a head from the chin and the face's width. Its
proportions are those of a drawn bust, in face widths below the chin: a neck a third of a face
wide, shoulders sloping out to about one and a half face widths, a chest below them. They are a
prior, not a measurement: a drawing whose shoulders sit elsewhere is fitted by moving the hair
in front of or behind them.
"""

from __future__ import annotations

import numpy as np

from .constants import MAX_CAPSULES

__all__ = ["MAX_CAPSULES", "as_capsules", "bust", "cast", "clearance", "closest_on_axis", "push_out_of_capsules"]

#: The bust's capsules in face widths, chin-relative: (x, down, depth) of both ends and the
#: radius. Depth is towards the viewer, from the head's centre, in head radii.
_BUST = {
    "neck": ((0.0, -0.6, -0.15), (0.0, 0.55, -0.2), 0.17),
    "left shoulder": ((-0.1, 0.62, -0.25), (-1.2, 1.05, -0.3), 0.38),
    "right shoulder": ((0.1, 0.62, -0.25), (1.2, 1.05, -0.3), 0.38),
    "left chest": ((-0.5, 1.2, -0.3), (-0.6, 3.5, -0.3), 0.6),
    "right chest": ((0.5, 1.2, -0.3), (0.6, 3.5, -0.3), 0.6),
}


def bust(center, radius: float, face_width: float | None = None) -> np.ndarray:
    """The capsules ``(k, 7)`` of an anime bust under the head sphere ``center, radius``, whose
    chin is the sphere's lowest point and whose face is ``face_width`` world units wide (the
    sphere's diameter when not given: a head whose outline is the face)."""
    c = np.asarray(center, np.float64)
    r = float(radius)
    w = 2.0 * r if face_width is None else float(face_width)
    chin = c - np.array([0.0, r, 0.0])

    def point(p):
        x, down, depth = p
        return chin + np.array([x * w, -down * w, depth * r])

    return np.array([[*point(a), *point(b), rad * w] for a, b, rad in _BUST.values()])


def as_capsules(body) -> np.ndarray:
    """Any sequence of 7-vectors as a ``(k, 7)`` float array (``k`` may be 0)."""
    return np.asarray(body, np.float64).reshape(-1, 7)


def closest_on_axis(points: np.ndarray, body: np.ndarray) -> np.ndarray:
    """For points ``(..., 3)``: the closest point of every capsule's axis, ``(..., k, 3)``."""
    a, b = body[:, 0:3], body[:, 3:6]
    ab = b - a
    rel = np.asarray(points, np.float64)[..., None, :] - a
    s = np.clip(np.sum(rel * ab, axis=-1) / np.maximum(np.sum(ab * ab, axis=-1), 1e-12), 0.0, 1.0)
    return a + s[..., None] * ab


def clearance(points: np.ndarray, body: np.ndarray) -> np.ndarray:
    """Distance of points ``(..., 3)`` from every capsule's axis, ``(..., k)`` (inside where less
    than the radius)."""
    return np.linalg.norm(np.asarray(points, np.float64)[..., None, :] - closest_on_axis(points, body), axis=-1)


def push_out_of_capsules(points: np.ndarray, body: np.ndarray, reach: np.ndarray) -> np.ndarray:
    """Points ``(..., 3)`` moved out of each capsule's axis to at least ``reach`` ``(..., k)``
    (the capsules' radii, or less where a point may stay nearer), one capsule after another."""
    x = np.array(points, np.float64)
    for j in range(len(body)):
        q = closest_on_axis(x, body[j:j + 1])[..., 0, :]
        rel = x - q
        dist = np.linalg.norm(rel, axis=-1, keepdims=True)
        need = reach[..., j:j + 1]
        x = np.where(dist < need, q + rel / np.maximum(dist, 1e-12) * need, x)
    return x


def cast(origin: np.ndarray, rays: np.ndarray, body: np.ndarray) -> np.ndarray:
    """Exact ray parameter of the first hit of unit ``rays`` ``(..., 3)`` from ``origin`` on each
    capsule, ``(..., k)``, ``inf`` on a miss: the slow, plain reference for the renderers'
    casts (a cylinder, then the two end spheres)."""
    o = np.asarray(origin, np.float64)
    dd = np.asarray(rays, np.float64)
    best = np.full((*dd.shape[:-1], len(body)), np.inf)
    for j, (ax, ay, az, bx, by, bz, rad) in enumerate(body):
        a, b = np.array([ax, ay, az]), np.array([bx, by, bz])
        ab = b - a
        ab2 = ab @ ab
        oa = o - a
        bard, baoa, rdoa = dd @ ab, oa @ ab, dd @ oa
        qa = ab2 - bard * bard
        qb = ab2 * rdoa - baoa * bard
        qc = ab2 * (oa @ oa) - baoa * baoa - rad * rad * ab2
        h = qb * qb - qa * qc
        with np.errstate(invalid="ignore", divide="ignore"):
            t = (-qb - np.sqrt(np.maximum(h, 0.0))) / qa
        y = baoa + t * bard
        side = (h >= 0) & (qa > 1e-12) & (y > 0) & (y < ab2) & (t > 0)
        hit = np.where(side, t, np.inf)
        for end in (a, b):
            oc = o - end
            pb = dd @ oc
            ph = pb * pb - (oc @ oc - rad * rad)
            ts = -pb - np.sqrt(np.maximum(ph, 0.0))
            hit = np.minimum(hit, np.where((ph >= 0) & (ts > 0), ts, np.inf))
        best[..., j] = hit
    return best
