"""The shape grouping (sim.fracture.grouping.shape_levels): the worked example of docs/fracture.md, and its
rules on a random wall."""
import numpy as np
import pytest
from scipy.spatial import Delaunay

from sim.fracture.grouping import bond_levels, hops_from, shape_levels


def chain(n):
    pairs = np.array([[i, i + 1] for i in range(n - 1)])
    return pairs, 1.0 + 0.1 * np.arange(n - 1)   # lengths rise along the chain


def test_worked_example_of_the_docs():
    """docs/fracture.md: elements 0..7 in a chain, 0 and 1 hard, piece_level L = 2, ring_level R = 0.
    The brittle chain 2..7 alone has the paper's levels (+1) 1, 2, 1, 3, 1; the ring bond 2-3 may
    keep none (R = 0), so it and 5-6 (level 3 > L) are cracks at the top level H = 3."""
    pairs, lengths = chain(8)
    hard = np.zeros(8, bool)
    hard[:2] = True
    np.testing.assert_array_equal(bond_levels(pairs[2:], lengths[2:], 8) + 1, [1, 2, 1, 3, 1])
    np.testing.assert_array_equal(shape_levels(pairs, lengths, 8, hard, piece_level=2, ring_level=0),
                                  [0, 3, 3, 2, 1, 3, 1])
    # a ring of one level keeps the pair 2-3; a larger L keeps 5-6
    np.testing.assert_array_equal(shape_levels(pairs, lengths, 8, hard, piece_level=2, ring_level=1),
                                  [0, 3, 1, 2, 1, 3, 1])
    np.testing.assert_array_equal(shape_levels(pairs, lengths, 8, hard, piece_level=3, ring_level=1),
                                  [0, 4, 1, 2, 1, 3, 1])


def test_hops_from():
    pairs, _ = chain(6)
    np.testing.assert_array_equal(hops_from(np.eye(6, dtype=bool)[0], pairs, 6, 4), [0, 1, 2, 3, 4, 4])


@pytest.fixture(scope="module")
def wall():
    rng = np.random.default_rng(3)
    pts = rng.random((600, 3)) * [1.0, 1.0, 0.1]
    tri = Delaunay(pts)
    edges = np.vstack([tri.simplices[:, [a, b]] for a in range(4) for b in range(a + 1, 4)])
    pairs = np.unique(np.sort(edges, axis=1), axis=0)
    lengths = np.linalg.norm(pts[pairs[:, 0]] - pts[pairs[:, 1]], axis=1)
    hard = (np.abs(pts[:, 0] - 0.5) < 0.12) | ((pts[:, 1] > 0.6) & (pts[:, 1] < 0.75))   # a cross
    return pts, pairs, lengths, hard


@pytest.mark.parametrize("piece_level,ring_level", [(5, 2), (3, 0), (4, 9)])
def test_rules_on_a_random_wall(wall, piece_level, ring_level):
    pts, pairs, lengths, hard = wall
    n = len(pts)
    lv = shape_levels(pairs, lengths, n, hard, piece_level, ring_level)
    top = piece_level + 1
    ends = hard[pairs]
    assert lv.max() == top and lv.min() == 0
    np.testing.assert_array_equal(lv == 0, ends.all(axis=1))            # level 0 is exactly the shape
    assert np.all(lv[ends[:, 0] != ends[:, 1]] == top)                  # the outline is at the top
    brittle = ~ends.any(axis=1)
    sub = bond_levels(pairs[brittle], lengths[brittle], n) + 1
    kept = lv[brittle] < top
    np.testing.assert_array_equal(lv[brittle][kept], sub[kept])         # a kept level is the paper's
    assert np.all(sub[~kept] > 0)
    ring = hops_from(hard, pairs, n, 2)[pairs[brittle]].min(axis=1) == 1
    assert np.all((lv[brittle][ring] <= min(ring_level, piece_level)) | (lv[brittle][ring] == top))
    assert np.all((lv[brittle][~ring] <= piece_level) | (lv[brittle][~ring] == top))


def test_without_a_shape_it_is_the_papers_hierarchy(wall):
    pts, pairs, lengths, _ = wall
    n = len(pts)
    ref = bond_levels(pairs, lengths, n)
    np.testing.assert_array_equal(shape_levels(pairs, lengths, n, np.zeros(n, bool)), ref)
    np.testing.assert_array_equal(shape_levels(pairs, lengths, n, np.ones(n, bool)), ref)


def test_bad_input():
    pairs, lengths = chain(4)
    with pytest.raises(ValueError, match="hard_elements"):
        shape_levels(pairs, lengths, 4, np.zeros(3, bool))
    with pytest.raises(ValueError, match="piece_level"):
        shape_levels(pairs, lengths, 4, np.zeros(4, bool), piece_level=-1)
