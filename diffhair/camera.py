"""The one camera model both renderers use: a pinhole looking at the head.

Conventions (also in docs/pipeline.md): world units are head radii, +y is up and the face looks
along +z. Camera coordinates have x to the right, y down the image and z forward (depth > 0), so
a projected point is ``u = fx * x / z + cx``, ``v = fy * y / z + cy`` in pixels, with pixel
centres at half-integers. A *head box* (the pixel box of the head sphere's outline in a drawing)
fixes the principal point and the focal lengths; :func:`default_head_box` is the framing used
when none is given.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .errors import DiffhairError

#: Eye distance from the head centre, in head radii: a mild perspective, like a portrait lens.
DEFAULT_DISTANCE = 8.0


class Camera(eqx.Module):
    rotation: Float[Array, "3 3"]  # rows: camera x, y, z axes in world coordinates
    eye: Float[Array, "3"]
    focal: Float[Array, "2"]  # fx, fy in pixels
    principal: Float[Array, "2"]  # cx, cy in pixels
    width: int = eqx.field(static=True)
    height: int = eqx.field(static=True)

    def to_camera(self, points: Float[Array, "*n 3"]) -> Float[Array, "*n 3"]:
        return (points - self.eye) @ self.rotation.T

    def project(self, points: Float[Array, "*n 3"]) -> tuple[Float[Array, "*n 2"], Float[Array, "*n"]]:
        """Pixel coordinates and camera depth of world points."""
        pc = self.to_camera(points)
        z = pc[..., 2]
        zs = jnp.maximum(z, 1e-6)
        uv = pc[..., :2] / zs[..., None] * self.focal + self.principal
        return uv, z

    def pixel_scale(self, depth: Float[Array, "*n"]) -> Float[Array, "*n"]:
        """Pixels per world unit at a camera depth (billboards are round: geometric-mean focal)."""
        return jnp.sqrt(self.focal[0] * self.focal[1]) / jnp.maximum(depth, 1e-6)

    def pixel_rays(self) -> Float[Array, "h w 3"]:
        """World-space unit ray directions through every pixel centre."""
        v, u = jnp.meshgrid(jnp.arange(self.height) + 0.5, jnp.arange(self.width) + 0.5, indexing="ij")
        d = jnp.stack([(u - self.principal[0]) / self.focal[0], (v - self.principal[1]) / self.focal[1],
                       jnp.ones_like(u)], axis=-1)
        # Camera -> world and the norm written out: XLA on the CPU multiplies and reduces a minor
        # axis of 3 very slowly.
        d = sum(d[..., i:i + 1] * self.rotation[i] for i in range(3))
        x, y, z = d[..., 0], d[..., 1], d[..., 2]
        return d / jnp.sqrt(x * x + y * y + z * z)[..., None]

    @property
    def size(self) -> tuple[int, int]:
        return self.width, self.height


def default_head_box(width: int, height: int) -> tuple[float, float, float, float]:
    """Head sphere outline when a drawing gives none: centred, 40 % of the shorter side wide,
    its centre at 45 % of the height (room for bangs above and long hair below)."""
    side = 0.40 * min(width, height)
    cx, cy = 0.5 * width, 0.45 * height
    return (cx - side / 2, cy - side / 2, cx + side / 2, cy + side / 2)


def parse_head_box(text: str, width: int, height: int) -> tuple[float, float, float, float]:
    """Parse ``X0,Y0,X1,Y1`` and check it against an image of ``width`` x ``height``."""
    try:
        box = tuple(float(x) for x in text.split(","))
    except ValueError:
        raise DiffhairError(f"--head-box: expected X0,Y0,X1,Y1 as numbers, got {text!r}") from None
    if len(box) != 4 or not all(np.isfinite(box)):
        raise DiffhairError(f"--head-box: expected four finite numbers X0,Y0,X1,Y1, got {text!r}")
    x0, y0, x1, y1 = box
    if x1 - x0 < 4 or y1 - y0 < 4:
        raise DiffhairError(f"--head-box: box {text!r} is empty or under 4 px (need X0 < X1, Y0 < Y1)")
    if x1 <= 0 or y1 <= 0 or x0 >= width or y0 >= height:
        raise DiffhairError(f"--head-box: box {text!r} lies outside the {width}x{height} image")
    return box  # type: ignore[return-value]


def _look_rotation(forward: np.ndarray, up: np.ndarray) -> np.ndarray:
    z = forward / np.linalg.norm(forward)
    x = np.cross(z, up)  # camera x: right on screen with y down the image
    x = x / np.linalg.norm(x)
    y = np.cross(z, x)
    return np.stack([x, y, z])


def head_camera(
    width: int,
    height: int,
    *,
    head_center=(0.0, 0.0, 0.0),
    head_radius: float = 1.0,
    head_box: tuple[float, float, float, float] | None = None,
    yaw_deg: float = 0.0,
    pitch_deg: float = 0.0,
    roll_deg: float = 0.0,
    distance: float = DEFAULT_DISTANCE,
    dtype=jnp.float32,
) -> Camera:
    """A camera orbiting the head (yaw about +y, pitch about the camera's x axis) whose image of
    the head sphere fills ``head_box``; ``roll_deg`` tilts the head in the image, clockwise (a
    drawing's tilted head: the camera turns about its axis the other way, and a sphere's image
    does not change).

    A sphere of radius r at distance d subtends a disc of radius f * r / sqrt(d^2 - r^2) pixels,
    so each focal length follows from the box's half extent on its axis.
    """
    if head_box is None:
        head_box = default_head_box(width, height)
    x0, y0, x1, y1 = head_box
    c = np.asarray(head_center, dtype=np.float64)
    yaw, pitch = np.radians(yaw_deg), np.radians(pitch_deg)
    direction = np.array([np.sin(yaw) * np.cos(pitch), np.sin(pitch), np.cos(yaw) * np.cos(pitch)])
    eye = c + distance * head_radius * direction
    rot = _look_rotation(c - eye, np.array([0.0, 1.0, 0.0]))
    if roll_deg:
        r = np.radians(roll_deg)
        x, y = rot[0], rot[1]
        rot = np.stack([np.cos(r) * x - np.sin(r) * y, np.sin(r) * x + np.cos(r) * y, rot[2]])
    d = distance * head_radius
    k = np.sqrt(d * d - head_radius**2) / head_radius
    focal = np.array([(x1 - x0) / 2 * k, (y1 - y0) / 2 * k])
    principal = np.array([(x0 + x1) / 2, (y0 + y1) / 2])
    return Camera(jnp.asarray(rot, dtype), jnp.asarray(eye, dtype), jnp.asarray(focal, dtype),
                  jnp.asarray(principal, dtype), int(width), int(height))
