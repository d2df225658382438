import numpy as np

from diffhair import build
from diffhair.model import particles_jit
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
    pos = np.asarray(particles_jit(layout, hair).position)
    eye = np.array([0.0, 0.0, 8.0])
    assert split_count(layout, pos, eye) == 1
    order = draw_order(layout, pos, eye)
    assert sorted(order) == list(range(layout.n_particles))
    # One order for the whole strand (root first or tip first) paints far particles over near ones.
    single = [np.arange(layout.n_particles), np.arange(layout.n_particles)[::-1]]
    assert all(_later_is_nearer(o, pos, 0.3, eye) > 0 for o in single)
    assert _later_is_nearer(order, pos, 0.3, eye) == 0


def _loop_draw_order(layout, pos, eye, tol):
    """The slow, obvious order: strand by strand in the relative order, each one tip first or
    root first, or piece by piece when twisted."""
    from diffhair.order import merge_far_to_near

    dist = np.linalg.norm(pos - eye, axis=1)
    strands = relative_order(strands_far_to_near(dist[layout.first]), layout.left, layout.right, layout.levels)
    out = []
    for s in strands:
        a, n = int(layout.first[s]), int(layout.size[s])
        pieces = monotone_pieces(dist[a:a + n], tol)
        out.append(a + (pieces[0] if len(pieces) == 1 else merge_far_to_near(pieces, dist[a:a + n])))
    return np.concatenate(out)


def test_vectorised_order_matches_the_strand_by_strand_loop():
    from diffhair import head_camera, template
    from diffhair.templates import TEMPLATES

    twisted_views = 0
    for name in list(TEMPLATES) + ["hairpin"]:
        layout, hair, _ = build(template(name) if name != "hairpin" else _hairpin_style())
        pos = np.asarray(particles_jit(layout, hair).position, np.float64)
        for yaw in range(-180, 180, 30):
            for pitch in (-35, 0, 35):
                eye = np.asarray(head_camera(64, 64, yaw_deg=yaw, pitch_deg=pitch).eye, np.float64)
                want = _loop_draw_order(layout, pos, eye, 0.05 * float(layout.head_radius))
                np.testing.assert_array_equal(draw_order(layout, pos, eye), want)
                twisted_views += split_count(layout, pos, eye) > 0
    assert twisted_views > 5  # the twisted path was exercised, not only the vectorised one


def test_merge_of_twisted_pieces_is_the_heap_merge():
    """The vectorised merge against heapq.merge, on pieces that turn back within the tolerance
    (not sorted), with ties in distance across pieces."""
    import heapq

    from diffhair.order import merge_far_to_near

    rng = np.random.default_rng(7)
    for _ in range(300):
        n = int(rng.integers(2, 40))
        distance = np.round(rng.uniform(0.0, 3.0, n), 1)  # rounded: equal distances happen
        cuts = np.sort(rng.choice(np.arange(1, n), size=int(rng.integers(0, min(4, n - 1) + 1)), replace=False))
        pieces = [p[::-1] if rng.random() < 0.5 else p for p in np.split(np.arange(n), cuts)]
        runs = [[(-distance[i], k, i) for i in p] for k, p in enumerate(pieces)]
        want = np.array([i for _, _, i in heapq.merge(*runs)])
        np.testing.assert_array_equal(merge_far_to_near(pieces, distance), want)
