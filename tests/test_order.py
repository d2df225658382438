import numpy as np

from diffhair import build, particles
from diffhair.order import draw_order, monotone_pieces, relative_order, split_count, strands_far_to_near
from diffhair.style import Strand, Style

LEVELS = [2, 1, 0, 1, 2]
LEFT = [-1, 0, 1, 2, 3]
RIGHT = [1, 2, 3, 4, -1]


def test_relative_order_on_a_neighbour_chain():
    # Worked by hand through the paper's RenderRelativeOrder pseudo-code.
    assert relative_order([0, 1, 2, 3, 4], LEFT, RIGHT, LEVELS) == [2, 1, 0, 3, 4]
    assert relative_order([4, 3, 2, 1, 0], LEFT, RIGHT, LEVELS) == [2, 3, 4, 1, 0]


def test_relative_order_higher_level_ends_in_front_of_lower_neighbour():
    order = relative_order([0, 1], [-1, 0], [1, -1], [2, 0])  # far strand is 'front'
    assert order == [1, 0]  # the back-level neighbour is drawn first despite being nearer


def test_strands_far_to_near():
    assert list(strands_far_to_near(np.array([3.0, 5.0, 4.0]))) == [1, 2, 0]


def test_monotone_pieces_split_where_distance_turns():
    d = np.array([6.0, 5.0, 4.0, 3.0, 3.5, 4.0])
    pieces = monotone_pieces(d, tolerance=0.25)
    assert [list(p) for p in pieces] == [[0, 1, 2, 3], [5, 4]]
    untwisted = monotone_pieces(np.array([1.0, 2.0, 3.0]), 0.25)
    assert [list(p) for p in untwisted] == [[2, 1, 0]]  # root nearer: tip first


def _hairpin_style():
    # Off to the side of the head, coming towards the eye and going back: eye distance turns.
    s = np.linspace(0.0, 1.0, 7)
    pts = np.stack([np.full(7, 2.0), 1.0 - 1.2 * s, 1.0 + 1.5 * np.sin(np.pi * s)], axis=1)
    return Style("hairpin", [Strand(pts, 0.3, 1)], particles=60)


def _later_is_nearer(order, pos, radius, eye):
    dist = np.linalg.norm(pos - eye, axis=1)
    rank = np.empty(len(order), int)
    rank[order] = np.arange(len(order))
    bad = 0
    for i in range(len(pos)):
        for j in range(len(pos)):
            overlap = np.linalg.norm(pos[i, :2] - pos[j, :2]) < radius
            if overlap and rank[i] > rank[j] and dist[i] > dist[j] + 1e-6:
                bad += 1  # i is drawn over j although it is farther
    return bad


def test_twisted_strand_is_split_and_drawn_far_to_near():
    layout, hair, _ = build(_hairpin_style())
    pos = np.asarray(particles(layout, hair).position)
    eye = np.array([0.0, 0.0, 8.0])
    assert split_count(layout, pos, eye) == 1
    order = draw_order(layout, pos, eye)
    assert sorted(order) == list(range(layout.n_particles))
    # One order for the whole strand (root first or tip first) paints far particles over near ones.
    single = [np.arange(layout.n_particles), np.arange(layout.n_particles)[::-1]]
    assert all(_later_is_nearer(o, pos, 0.3, eye) > 0 for o in single)
    assert _later_is_nearer(order, pos, 0.3, eye) == 0
