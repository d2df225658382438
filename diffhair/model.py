"""The hair model (paper 3.1): strands -> billboard particles with widths, tangents and normals.

A model is split in two:

* :class:`HairLayout`, the structure fixed when a style is built (how many particles each
  strand has and at which arc-length fractions, which particles are specular samples, the
  left/right neighbours, relative depth levels and reference-buffer identities). It is a pytree
  of integer and float arrays, held as numpy on the host (the draw order reads it there) and
  passed to jitted functions as an ordinary argument, so one compile serves every model of the
  same sizes; :func:`pad_model` brings different models to one size.
* :class:`HairParams` and :class:`ShadingParams`, the differentiable pytrees (control points,
  widths, light, tones, highlight parameters) that fitting optimises.
"""

from __future__ import annotations

from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .body import as_capsules
from .constants import ID_CHANNELS
from .physics import settle as settle_outside
from .spline import dense_curve, resample_by_arc_length
from .style import Shading, Specular, Style, Tones



# ----------------------------------------------------------------------------- pytrees


class HairParams(eqx.Module):
    points: Float[Array, "s c 3"]  # control points, padded past counts[s] with the tip
    widths: Float[Array, "s"]


class ShadingParams(eqx.Module):
    light_direction: Float[Array, "3"]
    light_color: Float[Array, "3"]
    hair_thresholds: Float[Array, "k"]
    hair_colors: Float[Array, "k+1 3"]
    skin_thresholds: Float[Array, "j"]
    skin_colors: Float[Array, "j+1 3"]
    outline_threshold: Float[Array, ""]
    outline_color: Float[Array, "3"]
    ks: Float[Array, ""]
    weight: Float[Array, ""]
    shininess: Float[Array, ""]
    spec_threshold: Float[Array, ""]
    merge_distance: Float[Array, ""]
    link_distance: Float[Array, ""]
    strip_width: Float[Array, ""]
    zigzag: Float[Array, ""]
    spec_color: Float[Array, "3"]


class Particles(NamedTuple):
    position: Float[Array, "n 3"]
    tangent: Float[Array, "n 3"]  # unit T, pointing towards the root (T_i = p_{i-1} - p_i)
    normal: Float[Array, "n 3"]  # unit N, away from the head
    width: Float[Array, "n"]  # billboard diameter, world units: strand width * f(t)
    t: Float[Array, "n"]


class HairLayout(eqx.Module):
    counts: np.ndarray  # (s,) real control points per strand
    strand: np.ndarray  # (n,) strand of each particle, strands contiguous, root first
    t: np.ndarray  # (n,) arc-length fraction from root (0) to tip (1)
    first: np.ndarray  # (s,) index of each strand's root particle
    size: np.ndarray  # (s,) particles per strand (0 for a padding strand)
    spec_index: np.ndarray  # (m,) particles that are specular samples, strand-contiguous
    spec_strand: np.ndarray  # (m,) their strand, -1 for padding samples
    left: np.ndarray  # (s,) left neighbour or -1
    right: np.ndarray  # (s,) right neighbour or -1
    levels: np.ndarray  # (s,) relative depth level 0 back, 1 middle, 2 front
    ids: np.ndarray  # (s, ID_CHANNELS) unit identity vectors for the reference buffer
    head_center: np.ndarray  # (3,)
    head_radius: np.ndarray  # ()
    shift_x: np.ndarray  # ()
    body: np.ndarray  # (k, 7) capsules under the head (diffhair.body), k = 0 for none

    @property
    def n_strands(self) -> int:
        return len(self.counts)

    @property
    def n_particles(self) -> int:
        return len(self.strand)

    @property
    def n_specular(self) -> int:
        return len(self.spec_index)

    @property
    def real_strands(self) -> np.ndarray:
        """Which strands are real (padding strands have no particles)."""
        return np.asarray(self.size) > 0


# ----------------------------------------------------------------------------- geometry


def width_profile(t, shift_x: float = 0.2):
    """The paper's billboard scale f(t) = sin((t + shiftX) pi / (1 + shiftX))."""
    return jnp.sin((t + shift_x) * jnp.pi / (1.0 + shift_x))


def root_fade(t):
    """The silhouette fade g(t) = (1 - cos(t pi)) / 2: 0 at the root, 1 at the tip (paper 3.3)."""
    return 0.5 * (1.0 - jnp.cos(t * jnp.pi))


def safe_normalize(x, fallback):
    """x / |x|, or ``fallback`` where |x| is ~0; NaN-free in value and gradient."""
    sq = jnp.sum(x * x, axis=-1, keepdims=True)
    ok = sq > 1e-18
    return jnp.where(ok, x / jnp.sqrt(jnp.where(ok, sq, 1.0)), fallback)


def perpendicular(v):
    """A unit vector perpendicular to unit ``v`` (cross with the world axis least aligned)."""
    ex = jnp.broadcast_to(jnp.array([1.0, 0.0, 0.0], v.dtype), v.shape)
    ey = jnp.broadcast_to(jnp.array([0.0, 1.0, 0.0], v.dtype), v.shape)
    axis = jnp.where(jnp.abs(v[..., :1]) < 0.9, ex, ey)
    return safe_normalize(jnp.cross(v, axis), ey)


#: Below this sine of the angle between T and H, a strand runs straight out of the head and
#: R = T x H has no direction of its own (in float32 it is rounding noise, about 1e-7 long): a
#: fixed perpendicular of T is blended in, fully at sine 0.
RADIAL_SINE = 1.0e-2


def strand_normals(tangent: Float[Array, "n 3"], outward: Float[Array, "n 3"]) -> Float[Array, "n 3"]:
    """N = normalize(R x T) with R = T x H (SPEC 1): perpendicular to T, facing away from the head.

    (The paper's normalize(T) x normalize(R) points into the head.) T and H are unit, so |R| is
    the sine of their angle; where it falls under :data:`RADIAL_SINE` (a radial strand) a fixed
    perpendicular of T is blended into R, continuously, so the normal is stable instead of
    following float rounding, and no NaN appears.
    """
    r = jnp.cross(tangent, outward)
    sine = jnp.sqrt(jnp.sum(r * r, axis=-1, keepdims=True))
    fixed = perpendicular(tangent)
    r = r + jnp.maximum(RADIAL_SINE - sine, 0.0) * fixed
    r = safe_normalize(r, fixed)
    return safe_normalize(jnp.cross(r, tangent), outward)


def particles(layout: HairLayout, hair: HairParams) -> Particles:
    """Billboard particles of every strand (differentiable in control points and widths)."""
    curve, cum = dense_curve(hair.points, layout.counts)
    pos = resample_by_arc_length(curve, cum, layout.strand, layout.t)
    return particle_frames(layout, pos, hair.widths)


#: :func:`particles` compiled, for callers on the host (one compile per model size).
particles_jit = jax.jit(particles)


def segment_ends(layout: HairLayout):
    """The particle each particle's segment splat runs to (:mod:`diffhair.render.splat`): the
    next one along its strand, itself at the tip."""
    strand = jnp.asarray(layout.strand)
    idx = jnp.arange(strand.shape[0])
    last = jnp.asarray(layout.first)[strand] + jnp.asarray(layout.size)[strand] - 1
    return jnp.where(idx < last, idx + 1, idx)


def particle_frames(layout: HairLayout, pos: Float[Array, "n 3"], widths: Float[Array, "s"]) -> Particles:
    """Tangents, normals and billboard widths of particles at ``pos`` (from the spline, or from
    the spring-mass chain when animating)."""
    n = layout.n_particles
    idx = jnp.arange(n)
    first, size, strand = jnp.asarray(layout.first), jnp.asarray(layout.size), jnp.asarray(layout.strand)
    is_root = idx == first[strand]
    a = jnp.where(is_root, idx, idx - 1)  # T_i = p_{i-1} - p_i, and T_1 = p_1 - p_2 at the root
    b = jnp.where(is_root, idx + 1, idx)
    last = first + jnp.maximum(size, 1) - 1
    chord = pos[first] - pos[last]
    up = jnp.broadcast_to(jnp.array([0.0, 1.0, 0.0], pos.dtype), chord.shape)
    chord = safe_normalize(chord, up)[strand]
    tangent = safe_normalize(pos[a] - pos[b], chord)
    center = jnp.asarray(layout.head_center, pos.dtype)
    front = jnp.broadcast_to(jnp.array([0.0, 0.0, 1.0], pos.dtype), pos.shape)
    outward = safe_normalize(pos - center, front)
    normal = strand_normals(tangent, outward)
    t = jnp.asarray(layout.t, pos.dtype)
    width = widths[strand] * width_profile(t, layout.shift_x)
    return Particles(pos, tangent, normal, width, t)


# ----------------------------------------------------------------------------- building


#: Below this width factor f(t), particles are spaced in proportion to their width, so the
#: narrowing tip stays a continuous point instead of a trail of dots.
TIP_WIDTH = 0.3
TIP_FLOOR = 0.05


def particle_fractions(n: int, shift_x: float) -> np.ndarray:
    """Arc-length fractions of a strand's ``n`` particles: uniform where the billboard is wide,
    and, where f(t) falls under :data:`TIP_WIDTH` near the tip, spaced in proportion to f so
    that neighbouring billboards keep overlapping down to the point."""
    t = np.linspace(0.0, 1.0, 4001)
    f = np.sin((t + shift_x) * np.pi / (1.0 + shift_x))
    tip = t > 0.5
    density = np.where(tip, 1.0 / np.clip(f / TIP_WIDTH, TIP_FLOOR, 1.0), 1.0)
    cdf = np.concatenate([[0.0], np.cumsum(0.5 * (density[1:] + density[:-1]) * np.diff(t))])
    return np.interp(np.linspace(0.0, cdf[-1], n), cdf, t)


def allocate_particles(lengths: np.ndarray, total: int, minimum: int = 2) -> np.ndarray:
    """Share ``total`` particles among strands in proportion to length (largest remainder)."""
    lengths = np.maximum(np.asarray(lengths, dtype=np.float64), 1e-9)
    share = total * lengths / lengths.sum()
    n = np.maximum(np.floor(share).astype(int), minimum)
    while n.sum() < total:
        n[np.argmax(share - n)] += 1
    while n.sum() > total:
        over = np.where(n > minimum, n - share, -np.inf)
        n[np.argmax(over)] -= 1
    return n


def find_neighbours(roots: np.ndarray, center: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Left and right neighbour of each strand from root positions (paper 3.2): the nearest root
    on each side along the head's horizontal tangent at the root, -1 where there is none."""
    s = len(roots)
    rel = roots - center
    # Horizontal tangent of the head at the root: +x on the face, wrapping around the back.
    side = np.stack([rel[:, 2], np.zeros(s), -rel[:, 0]], axis=1)
    side /= np.maximum(np.linalg.norm(side, axis=1, keepdims=True), 1e-9)
    left = np.full(s, -1)
    right = np.full(s, -1)
    for i in range(s):
        d = roots - roots[i]
        along = d @ side[i]
        dist = np.linalg.norm(d, axis=1)
        dist[i] = np.inf
        for sign, out in ((1.0, right), (-1.0, left)):
            cand = np.where(sign * along > 0.25 * dist, dist, np.inf)
            j = int(np.argmin(cand))
            if np.isfinite(cand[j]):
                out[i] = j
    return left, right


def simplex_vertices(n: int = ID_CHANNELS + 1) -> np.ndarray:
    """``n`` unit vectors in ``n - 1`` dimensions with equal pairwise distance (a regular simplex)."""
    e = np.eye(n) - 1.0 / n
    q, _ = np.linalg.qr(e.T)
    v = e @ q[:, : n - 1]
    return v / np.linalg.norm(v, axis=1, keepdims=True)


#: Point pairs past which strand closeness is taken from each point's nearest neighbours only,
#: and the samples of a strand it looks at (a template strand has 25).
MAX_CLOSE_PAIRS = 5_000_000
CLOSENESS_SAMPLES = 32


def strand_closeness(points: list[np.ndarray], widths: np.ndarray):
    """Sparse (s, s) closeness of strands: 1 - d / (2 (w_i + w_j)) where the closest approach d of
    their polylines' samples is under 2 (w_i + w_j), else 0. Point pairs come from a k-d tree
    within the largest such reach (exactly what comparing every pair of strands gives); a model
    so crowded that they pass ``MAX_CLOSE_PAIRS`` takes each point's 32 nearest instead, and a
    strand of more than ``CLOSENESS_SAMPLES`` samples is looked at through that many."""
    from scipy import sparse
    from scipy.spatial import cKDTree

    s = len(points)
    widths = np.asarray(widths, np.float64)
    points = [p if len(p) <= CLOSENESS_SAMPLES else p[np.linspace(0, len(p) - 1, CLOSENESS_SAMPLES).round().astype(int)]
              for p in points]
    owner = np.repeat(np.arange(s), [len(p) for p in points])
    pts = np.concatenate(points)
    tree = cKDTree(pts)
    reach = 4.0 * widths.max()
    if tree.count_neighbors(tree, reach) <= 2 * MAX_CLOSE_PAIRS + len(pts):
        pairs = tree.query_pairs(reach, output_type="ndarray")
    else:
        _, nearest = tree.query(pts, k=min(33, len(pts)))
        pairs = np.stack([np.repeat(np.arange(len(pts)), nearest.shape[1]), nearest.ravel()], axis=1)
    i, j = owner[pairs[:, 0]], owner[pairs[:, 1]]
    keep = i != j
    d = np.linalg.norm(pts[pairs[keep, 0]] - pts[pairs[keep, 1]], axis=1)
    lo, hi = np.minimum(i[keep], j[keep]), np.maximum(i[keep], j[keep])
    key, inverse = np.unique(lo * s + hi, return_inverse=True)
    closest = np.full(len(key), np.inf)
    np.minimum.at(closest, inverse, d)
    a, b = key // s, key % s
    c = np.maximum(0.0, 1.0 - closest / (2.0 * (widths[a] + widths[b])))
    m = sparse.coo_matrix((np.concatenate([c, c]), (np.concatenate([a, b]), np.concatenate([b, a]))), shape=(s, s))
    return m.tocsr()


def assign_identities(points: list[np.ndarray], widths: np.ndarray, left, right) -> np.ndarray:
    """Greedy colouring of strands that touch in 3D (or are neighbours) with the simplex's
    vertices, so strands that can meet on screen get different reference colours."""
    s = len(points)
    verts = simplex_vertices()
    closeness = strand_closeness(points, widths).tolil()
    for i in range(s):
        for j in (left[i], right[i]):
            if j >= 0:
                closeness[i, j] = closeness[j, i] = max(closeness[i, j], 1.0)
    closeness = closeness.tocsr()
    closeness.eliminate_zeros()
    colour = np.full(s, -1)
    total = np.asarray(closeness.sum(axis=1)).ravel()
    for i in np.argsort(-total, kind="stable"):
        row = slice(closeness.indptr[i], closeness.indptr[i + 1])
        cost = np.zeros(len(verts))
        taken = colour[closeness.indices[row]]
        np.add.at(cost, taken[taken >= 0], closeness.data[row][taken >= 0])
        cost += 1e-3 * np.arange(len(verts))  # stable tie-break
        colour[i] = int(np.argmin(cost))
    return verts[colour]


def _dense_points(style: Style) -> list[np.ndarray]:
    """Polyline of each strand's control points densified by linear interpolation (for building)."""
    out = []
    for s in style.strands:
        p = np.asarray(s.points)
        k = np.linspace(0, len(p) - 1, 4 * (len(p) - 1) + 1)
        lo = np.minimum(np.floor(k).astype(int), len(p) - 2)
        w = (k - lo)[:, None]
        out.append(p[lo] * (1 - w) + p[lo + 1] * w)
    return out


def particle_counts(style: Style) -> np.ndarray:
    """Particles of each strand: shares of the style's total in proportion to strand length."""
    lengths = np.array([np.linalg.norm(np.diff(np.asarray(s.points), axis=0), axis=1).sum() for s in style.strands])
    return allocate_particles(lengths, style.particles)


def specular_samples(n: int, ratio: float) -> np.ndarray:
    """Which of a strand's ``n`` particles are specular samples (evenly spread, ends included)."""
    q = max(2, int(round(ratio * n)))
    return np.unique(np.round(np.linspace(0, n - 1, q)).astype(int))


def model_sizes(style: Style) -> tuple[int, int, int]:
    """(strands, control points, specular samples) that :func:`build` makes of a style."""
    spec = sum(len(specular_samples(n, style.specular_ratio)) for n in particle_counts(style))
    return len(style.strands), max(len(s.points) for s in style.strands), int(spec)


def build(style: Style, dtype=jnp.float32, *, settle: bool = True) -> tuple[HairLayout, HairParams, ShadingParams]:
    """Turn a validated style into its static layout and differentiable parameters.

    With ``settle`` (the paper's initialisation), strands whose spline dips into the head sphere
    are moved out of it by the spring-mass settle; strands already outside are left exactly as
    they are.
    """
    strands = style.strands
    counts = np.array([len(s.points) for s in strands])
    c = int(counts.max())
    padded = np.zeros((len(strands), c, 3))
    for i, s in enumerate(strands):
        p = np.asarray(s.points, dtype=np.float64)
        padded[i, : len(p)] = p
        padded[i, len(p):] = p[-1]
    if settle:
        padded = settle_outside(padded, counts, style.head_center, style.head_radius)
    size = particle_counts(style)
    first = np.concatenate([[0], np.cumsum(size)[:-1]])
    strand = np.repeat(np.arange(len(strands)), size)
    t = np.concatenate([particle_fractions(n, style.shift_x) for n in size])
    spec_index = np.concatenate([first[i] + specular_samples(n, style.specular_ratio) for i, n in enumerate(size)])
    center = np.asarray(style.head_center, dtype=np.float64)
    roots = padded[:, 0]
    left, right = find_neighbours(roots, center)
    widths = np.array([s.width for s in strands])
    ids = assign_identities(_dense_points(style), widths, left, right)
    layout = HairLayout(
        counts=counts, strand=strand, t=t, first=first, size=size, spec_index=spec_index,
        spec_strand=strand[spec_index], left=left, right=right,
        levels=np.array([s.level for s in strands]), ids=ids, head_center=center,
        head_radius=np.asarray(float(style.head_radius)), shift_x=np.asarray(float(style.shift_x)),
        body=as_capsules(style.body))
    hair = HairParams(jnp.asarray(padded, dtype), jnp.asarray(widths, dtype))
    return layout, hair, shading_params(style.shading, dtype)


def pad_model(layout: HairLayout, hair: HairParams, n_strands: int, n_points: int,
              n_specular: int) -> tuple[HairLayout, HairParams]:
    """The same model at larger sizes, so that models of different templates share one compile:
    extra strands without particles, extra control points repeating each tip, extra specular
    samples that never mark. It renders exactly as the original."""
    s, c, _ = hair.points.shape
    m = layout.n_specular
    if n_strands < s or n_points < c or n_specular < m:
        raise ValueError(f"pad_model: cannot shrink ({s}, {c}, {m}) to ({n_strands}, {n_points}, {n_specular})")
    ps, pc, pm = n_strands - s, n_points - c, n_specular - m
    pts = np.asarray(hair.points)
    pts = np.concatenate([pts, np.repeat(pts[:, -1:], pc, axis=1)], axis=1)
    top = np.asarray(layout.head_center) + np.array([0.0, float(layout.head_radius), 0.0])
    pts = np.concatenate([pts, np.broadcast_to(top, (ps, n_points, 3))], axis=0)
    widths = np.concatenate([np.asarray(hair.widths), np.full(ps, 1e-3)])
    i = lambda a, v: np.concatenate([np.asarray(a), np.full(ps, v, dtype=np.asarray(a).dtype)])  # noqa: E731
    padded = HairLayout(
        counts=i(layout.counts, 2), strand=layout.strand, t=layout.t, first=i(layout.first, 0),
        size=i(layout.size, 0),
        spec_index=np.concatenate([layout.spec_index, np.zeros(pm, dtype=layout.spec_index.dtype)]),
        spec_strand=np.concatenate([layout.spec_strand, np.full(pm, -1, dtype=layout.spec_strand.dtype)]),
        left=i(layout.left, -1), right=i(layout.right, -1), levels=i(layout.levels, 0),
        ids=np.concatenate([layout.ids, np.zeros((ps, layout.ids.shape[1]))]),
        head_center=layout.head_center, head_radius=layout.head_radius, shift_x=layout.shift_x, body=layout.body)
    dtype = hair.points.dtype
    return padded, HairParams(jnp.asarray(pts, dtype), jnp.asarray(widths, dtype))


def shading_params(sh: Shading, dtype=jnp.float32) -> ShadingParams:
    a = lambda v: jnp.asarray(np.asarray(v, dtype=np.float64), dtype)  # noqa: E731
    sp = sh.specular
    light = np.asarray(sh.light_direction, dtype=np.float64)
    return ShadingParams(
        light_direction=a(light / np.linalg.norm(light)), light_color=a(sh.light_color),
        hair_thresholds=a(sh.hair_tones.thresholds), hair_colors=a(sh.hair_tones.colors),
        skin_thresholds=a(sh.skin_tones.thresholds), skin_colors=a(sh.skin_tones.colors),
        outline_threshold=a(sh.outline.threshold), outline_color=a(sh.outline.color),
        ks=a(sp.ks), weight=a(sp.weight), shininess=a(sp.shininess), spec_threshold=a(sp.threshold),
        merge_distance=a(sp.merge_distance), link_distance=a(sp.link_distance),
        strip_width=a(sp.strip_width), zigzag=a(sp.zigzag), spec_color=a(sp.color))


def to_style(base: Style, layout: HairLayout, hair: HairParams, shading: ShadingParams) -> Style:
    """Write fitted parameters back into a style (the inverse of :func:`build`)."""
    from .style import Outline, Strand

    pts = np.asarray(jax.device_get(hair.points), dtype=np.float64)
    widths = np.asarray(jax.device_get(hair.widths), dtype=np.float64)
    strands = [Strand(pts[i, : layout.counts[i]].copy(), float(max(widths[i], 1e-4)), int(layout.levels[i]))
               for i in np.nonzero(layout.real_strands)[0]]
    g = {k: np.asarray(jax.device_get(v), dtype=np.float64) for k, v in vars(shading).items()}
    col = lambda v: tuple(float(x) for x in np.clip(v, 0.0, 1.0))  # noqa: E731
    sh = Shading(
        light_direction=tuple(float(x) for x in g["light_direction"]), light_color=col(g["light_color"]),
        hair_tones=Tones([float(x) for x in g["hair_thresholds"]], [col(c) for c in g["hair_colors"]]),
        skin_tones=Tones([float(x) for x in g["skin_thresholds"]], [col(c) for c in g["skin_colors"]]),
        outline=Outline(float(g["outline_threshold"]), col(g["outline_color"])),
        specular=Specular(ks=float(g["ks"]), weight=float(np.clip(g["weight"], 0, 1)),
                          shininess=float(g["shininess"]), threshold=float(g["spec_threshold"]),
                          merge_distance=float(g["merge_distance"]), link_distance=float(g["link_distance"]),
                          strip_width=float(g["strip_width"]), zigzag=float(g["zigzag"]),
                          color=col(g["spec_color"])))
    return base.replace(strands=strands, shading=sh)
