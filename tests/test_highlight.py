"""The specular pipeline on a crafted three-strand scene: groups, merge, links, strips."""

import functools

import jax
import numpy as np
from skimage.measure import label

from diffhair import Style, build, head_camera, particles
from diffhair.render import Renderer, Sharpness
from diffhair.render.highlight import link_groups, specular_groups
from diffhair.style import Shading, Specular, Strand

SIZE = 160


def _bulging(x):
    s = np.linspace(0.0, 1.0, 6)
    return np.stack([np.full(6, x), 0.9 - 1.3 * s, 1.25 + 0.35 * np.sin(np.pi * s)], axis=1)


def three_strands(**spec) -> Style:
    strands = [Strand(_bulging(x), 0.4, 1) for x in (-0.36, 0.0, 0.36)]
    sp = dict(weight=0.5, shininess=8.0, threshold=0.83, merge_distance=0.3, link_distance=0.6, strip_width=0.35)
    sp.update(spec)
    return Style("three", strands, particles=150, specular_ratio=0.5,
                 shading=Shading(light_direction=(0.0, 0.35, 1.0), specular=Specular(**sp)))


@functools.partial(jax.jit, static_argnums=3)
def _groups_and_links(layout, hair, shading, max_groups):
    # One program: run op by op, the stages compiled each of their operations alone (minutes).
    groups = specular_groups(layout, particles(layout, hair), shading, Sharpness.hard().specular, max_groups)
    return groups, link_groups(layout, groups, shading.link_distance)


def _structure(style):
    layout, hair, shading = build(style)
    return (layout, *_groups_and_links(layout, hair, shading, 16))


def test_one_group_per_strand_linked_into_one_strip():
    layout, groups, links = _structure(three_strands())
    assert list(layout.right) == [1, 2, -1]
    valid = np.asarray(groups.valid)
    assert valid.sum() == 3
    assert list(np.asarray(groups.strand)[valid]) == [0, 1, 2]
    # Each merged point is the mean of a run of consecutive marked samples of its strand.
    marked = np.asarray(groups.marked)
    for s in range(3):
        run = np.nonzero(marked & (layout.spec_strand == s))[0]
        assert len(run) >= 2 and np.all(np.diff(run) == 1)
    assert list(np.asarray(links.succ)[:3]) == [1, 2, -1]
    assert list(np.asarray(links.pred)[:3]) == [-1, 0, 1]
    assert list(np.asarray(links.rank)[:3]) == [0, 1, 2]
    assert list(np.asarray(links.length)[:3]) == [3, 3, 3]


def test_merge_distance_cuts_groups():
    layout, groups, links = _structure(three_strands(merge_distance=0.01))
    marked = int(np.asarray(groups.marked).sum())
    assert int(np.asarray(groups.valid).sum()) == marked  # every marked sample alone
    layout, groups, links = _structure(three_strands(link_distance=0.01))
    assert int(np.sum(np.asarray(links.succ) >= 0)) == 0  # too far to link


def test_highlight_layer_is_made_of_strips_and_linking_changes_it():
    camera = head_camera(SIZE, SIZE)
    layout, hair, shading = build(three_strands())
    linked = Renderer(layout, SIZE, SIZE)(hair, shading, camera)
    layout, hair, shading = build(three_strands(link_distance=0.01))
    apart = Renderer(layout, SIZE, SIZE)(hair, shading, camera)
    h1, h0 = np.asarray(linked.highlight), np.asarray(apart.highlight)
    # Linked: one strip across the three strands; too far apart to link: no strip, and a merged
    # point alone is not drawn (the layer is made only of strips).
    assert h1.max() > 0.9 and label(h1 > 0.5).max() == 1
    assert h0.max() < 1e-3 and int(apart.stats["groups"]) == 3
    assert int(linked.stats["links"]) == 2 and int(apart.stats["links"]) == 0
    # The strip spans the three strands horizontally: highlight columns cover most of the hair's.
    cols = np.nonzero(h1.max(axis=0) > 0.5)[0]
    hair_cols = np.nonzero(np.asarray(linked.coverage).max(axis=0) > 0.5)[0]
    assert cols.max() - cols.min() > 0.5 * (hair_cols.max() - hair_cols.min())
    # Highlight only on hair.
    assert np.all(h1 <= np.asarray(linked.coverage) + 1e-6)


def test_zigzag_has_teeth_on_the_tip_side():
    style = three_strands()
    layout, hair, shading = build(style)
    h = np.asarray(Renderer(layout, SIZE, SIZE)(hair, shading, head_camera(SIZE, SIZE)).highlight) > 0.5
    cols = np.nonzero(h.any(axis=0))[0]
    top = np.array([np.nonzero(h[:, c])[0].min() for c in cols])
    bottom = np.array([np.nonzero(h[:, c])[0].max() for c in cols])
    # The lower (tip-side) edge zigzags much more than the upper edge.
    assert np.abs(np.diff(bottom)).sum() > 1.5 * np.abs(np.diff(top)).sum()
