"""The paper's highlight strips baked into a texture, for MToon (which has no hair-highlight slot).

Marking, merging and linking (:mod:`diffhair.render.highlight`) use the light and the strands,
not the view, so which parts of which strands are highlight is fixed by the style: each merged
point that a strip links (a lone point is not drawn, as in the renderer) becomes a band across its
strand, ``strip_width`` long, with a zigzag edge (one tooth pair across the lock, the renderer's
TEETH_PER_LINK across a link). The bands are written into an atlas, one row block per strand (t
along, u across), which the ribbons read through TEXCOORD_0 as their emissive texture in the
style's highlight colour. What the bake cannot keep: the strips' screen-space path and width
(they follow the view in the renderer), and the highlight's fade where the strip ends.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from ..constants import TEETH_PER_LINK, max_groups
from ..model import HairLayout, HairParams, ShadingParams, particles
from ..render.highlight import link_groups, specular_groups

#: Texels along a strand and across it in the atlas.
ALONG, ACROSS = 256, 8
#: The membership step width of the renderer at hard settings (Sharpness.hard().specular).
HARD_SPECULAR = 0.005


def highlight_atlas(layout: HairLayout, hair: HairParams, shading: ShadingParams) -> tuple[np.ndarray, np.ndarray]:
    """The atlas (8-bit grey, ``ACROSS`` rows a strand, ``ALONG`` columns; 255 = highlight) and
    each particle's row block (its strand's index)."""
    parts = particles(layout, hair)
    groups = specular_groups(layout, parts, shading, jnp.asarray(HARD_SPECULAR), max_groups(layout.n_strands))
    links = link_groups(layout, groups, shading.link_distance)
    strand = np.asarray(groups.strand)
    drawn = np.asarray(groups.valid) & (np.asarray(links.length) >= 2)  # strips only: no lone marks
    pos, t = np.asarray(parts.position, np.float64), np.asarray(layout.t, np.float64)
    owner = np.asarray(layout.strand)
    lengths = np.zeros(layout.n_strands)
    for s in range(layout.n_strands):
        mine = owner == s
        if mine.sum() > 1:
            lengths[s] = np.linalg.norm(np.diff(pos[mine], axis=0), axis=1).sum()
    atlas = np.zeros((layout.n_strands * ACROSS, ALONG), np.uint8)
    tt = (np.arange(ALONG) + 0.5) / ALONG
    u = (np.arange(ACROSS) + 0.5) / ACROSS
    tooth = np.abs(2.0 * ((u * TEETH_PER_LINK / 2.0) % 1.0) - 1.0)  # 1 at the lock's edges, 0 between
    zig = float(np.asarray(shading.zigzag))
    width = float(np.asarray(shading.strip_width))
    for g in np.flatnonzero(drawn):
        s = strand[g]
        mine = np.flatnonzero(owner == s)
        centre = t[mine[np.argmin(np.linalg.norm(pos[mine] - np.asarray(groups.position)[g], axis=1))]]
        half = 0.5 * width / max(lengths[s], 1e-9)  # strip_width in world units, along the strand
        reach = half * (1.0 - 0.5 * np.clip(zig, 0.0, 1.0) * tooth)  # the zigzag edge across the lock
        band = np.abs(tt[None, :] - centre) <= reach[:, None]
        rows = atlas[s * ACROSS:(s + 1) * ACROSS]
        rows[band] = 255
    return atlas, owner


def atlas_texcoords(layout: HairLayout, owner: np.ndarray, texcoords: np.ndarray) -> np.ndarray:
    """The atlas coordinates of the ribbons' vertices (two a particle, ``texcoords`` their (t, u)): the texel
    centres of the vertex's strand's block, so neighbouring strands never bleed into each other."""
    n_rows = layout.n_strands * ACROSS
    s = np.repeat(owner, 2)[: len(texcoords)]
    t, u = texcoords[:, 0], texcoords[:, 1]
    x = (0.5 + t * (ALONG - 1)) / ALONG
    y = (s * ACROSS + 0.5 + u * (ACROSS - 1)) / n_rows
    return np.stack([x, y], axis=1)
