"""Hierarchical bond grouping (sim/fracture/grouping.py; paper 3.2 / figure 2, section 4 / figure 4).

Hand-made graphs with the levels worked out in the comments, invariants on random 3-D Delaunay
graphs, and the fast implementation checked against `reference_levels` below: a literal,
slow reading of docs/method.md §8 and §10 (clusters rebuilt by union-find at every level, bonds
visited one by one).
"""
import time

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import Delaunay

from sim.fracture.grouping import bond_levels, strength_from_levels


# ----------------------------------------------------------------------------------------------
# Reference implementation: the rules written out literally, no vectorisation.

def reference_levels(pairs, lengths, n, hard=None):
    pairs = [tuple(int(x) for x in p) for p in np.asarray(pairs).reshape(-1, 2)]
    lengths = [float(x) for x in lengths]
    m = len(pairs)
    level = [-1] * m
    order = sorted(range(m), key=lambda i: (lengths[i], i))     # shortest first, ties by index
    if hard is not None and any(bool(x) for x in hard):
        for i in range(m):                                      # map: the hard bonds are level 0
            if hard[i]:
                level[i] = 0
    else:
        used = set()                                            # level 0: greedy element matching
        for i in order:
            a, b = pairs[i]
            if a not in used and b not in used:
                level[i] = 0
                used.update((a, b))
    h = 1
    while any(lv < 0 for lv in level):
        parent = list(range(n))

        def find(x):
            while parent[x] != x:
                parent[x] = parent[parent[x]]
                x = parent[x]
            return x

        for i in range(m):                                      # clusters: bonds of levels < h
            if 0 <= level[i] < h:
                ra, rb = find(pairs[i][0]), find(pairs[i][1])
                if ra != rb:
                    parent[ra] = rb
        between = {}
        for i in range(m):
            if level[i] < 0:
                key = frozenset((find(pairs[i][0]), find(pairs[i][1])))
                between.setdefault(key, []).append(i)
        matched = set()
        for i in order:
            if level[i] >= 0:
                continue
            a, b = find(pairs[i][0]), find(pairs[i][1])
            if a == b:                                          # inside one cluster: level h
                level[i] = h
            elif a not in matched and b not in matched:         # match A, B: all A-B bonds get h
                matched.update((a, b))
                for j in between[frozenset((a, b))]:
                    level[j] = h
        h += 1
    return np.array(level, dtype=np.int64)


# ----------------------------------------------------------------------------------------------
# Helpers

def delaunay_graph(n, seed, dim=3):
    rng = np.random.default_rng(seed)
    pts = rng.random((n, dim))
    simplices = Delaunay(pts).simplices
    k = dim + 1
    edges = np.concatenate([simplices[:, [a, b]] for a in range(k) for b in range(a + 1, k)])
    edges = np.unique(np.sort(edges, axis=1), axis=0)
    edges = edges[rng.permutation(len(edges))]                  # bond index order != length order
    lengths = np.linalg.norm(pts[edges[:, 1]] - pts[edges[:, 0]], axis=1)
    return pts, edges, lengths


def cluster_labels(pairs, levels, n, h):
    """Connected components of the elements through the bonds of levels < h."""
    below = levels < h
    graph = coo_matrix((np.ones(below.sum()), (pairs[below, 0], pairs[below, 1])), shape=(n, n))
    return connected_components(graph, directed=False)[1]


def check_level0_matching(pairs, levels, n):
    """Level 0 is a maximal matching of elements."""
    at0 = levels == 0
    count = np.bincount(pairs[at0].ravel(), minlength=n)
    assert count.max() <= 1, "an element is in two level-0 bonds"
    covered = count > 0
    later = ~at0
    assert np.all(covered[pairs[later, 0]] | covered[pairs[later, 1]]), \
        "a bond with both ends free was left out of level 0"


def check_cluster_matchings(pairs, levels, n, start):
    """Every level h >= start is a maximal matching of the clusters below it (figure 2(c)-(e))."""
    big_h = int(levels.max())
    for h in range(start, big_h + 1):
        lab = cluster_labels(pairs, levels, n, h)
        a, b = lab[pairs[:, 0]], lab[pairs[:, 1]]
        at = levels == h
        inter = at & (a != b)
        assert inter.any(), f"level {h} matched nothing"
        keys = np.unique(np.stack([np.minimum(a, b)[inter], np.maximum(a, b)[inter]], axis=1), axis=0)
        ids = keys.ravel()
        assert len(np.unique(ids)) == len(ids), f"a cluster is matched twice at level {h}"
        partner = np.full(n, -1)
        partner[keys[:, 0]] = keys[:, 1]
        partner[keys[:, 1]] = keys[:, 0]
        later = levels > h
        assert not np.any(later & (partner[a] == b)), f"a bond between clusters matched at {h} was left over"
        assert not np.any(later & (a == b)), f"a bond inside a cluster waited past level {h}"
        assert np.all((partner[a[later]] >= 0) | (partner[b[later]] >= 0)), \
            f"a bond between two unmatched clusters waited past level {h}"
    assert len(np.unique(cluster_labels(pairs, levels, n, big_h + 1))) == \
        len(np.unique(cluster_labels(pairs, np.zeros_like(levels), n, 1)))


@pytest.fixture(scope="module")
def graph3d():
    return delaunay_graph(2000, seed=7)


# ----------------------------------------------------------------------------------------------
# Hand-made graphs

def test_chain_of_five_distinct_lengths():
    # 0 -b0(4)- 1 -b1(1)- 2 -b2(3)- 3 -b3(2)- 4; visiting order b1, b3, b2, b0.
    # Level 0: b1 (1,2) joins; b3 (3,4) joins; b2 (2,3) no, 2 is taken; b0 (0,1) no, 1 is taken.
    # Level 1: clusters {0} {1,2} {3,4}. b2 joins {1,2}-{3,4}: match -> 1.
    #          b0 joins {0}-{1,2}, but {1,2} is matched: wait.
    # Level 2: clusters {0} {1,2,3,4}: b0 -> 2.
    pairs = np.array([[0, 1], [1, 2], [2, 3], [3, 4]])
    lengths = np.array([4.0, 1.0, 3.0, 2.0])
    levels = bond_levels(pairs, lengths, 5)
    assert levels.tolist() == [2, 0, 1, 0]
    assert levels.dtype.kind == "i" and levels.shape == (4,)


def test_square_with_diagonal_groups_every_bond_between_two_clusters():
    # Square 0-1-2-3 with diagonal 0-2: b0 (0,1) 1.0, b1 (1,2) 1.1, b2 (2,3) 1.2, b3 (3,0) 1.3,
    # b4 (0,2) 1.5. Level 0: b0 joins; b1 no (1 taken); b2 joins; b3 and b4 no.
    # Level 1: clusters {0,1} {2,3}; b1 matches them, so b1, b3 AND the diagonal b4 all take
    # level 1 (figure 2(d),(e): every bond between the two clusters).
    pairs = np.array([[0, 1], [1, 2], [2, 3], [3, 0], [0, 2]])
    lengths = np.array([1.0, 1.1, 1.2, 1.3, 1.5])
    assert bond_levels(pairs, lengths, 4).tolist() == [0, 1, 0, 1, 1]


def test_triangle_with_tail():
    # Triangle 0,1,2 and tail 2-3-4: b0 (0,1) 1.0, b1 (1,2) 1.1, b2 (0,2) 1.2, b3 (2,3) 1.3,
    # b4 (3,4) 1.4. Level 0: b0 joins; b1, b2 no (1, 0 taken); b3 joins; b4 no (3 taken).
    # Level 1: clusters {0,1} {2,3} {4}. b1 matches {0,1}-{2,3}: b1 and b2 -> 1.
    #          b4 joins {2,3}-{4}, {2,3} is matched: wait.
    # Level 2: clusters {0,1,2,3} {4}: b4 -> 2.
    pairs = np.array([[0, 1], [1, 2], [0, 2], [2, 3], [3, 4]])
    lengths = np.array([1.0, 1.1, 1.2, 1.3, 1.4])
    levels = bond_levels(pairs, lengths, 5)
    assert levels.tolist() == [0, 1, 1, 0, 2]
    assert levels.max() == 2


# Figure-2-style example: 8 points in 2-D and their Delaunay triangulation (hard-coded; the test
# below checks it against scipy). Squared lengths in brackets.
FIG2_POINTS = np.array([[0.0, 0.0], [2.1, 0.2], [5.0, 1.3], [0.8, 3.1],
                        [4.2, 4.0], [7.1, 2.6], [2.3, 6.2], [6.4, 7.0]])
FIG2_PAIRS = np.array([
    [0, 1],   # b0  [4.45]
    [0, 3],   # b1  [10.25]
    [1, 2],   # b2  [9.62]
    [1, 3],   # b3  [10.10]
    [1, 4],   # b4  [18.85]
    [2, 4],   # b5  [7.93]
    [2, 5],   # b6  [6.10]
    [3, 4],   # b7  [12.37]
    [3, 6],   # b8  [11.86]
    [4, 5],   # b9  [10.37]
    [4, 6],   # b10 [8.45]
    [4, 7],   # b11 [13.84]
    [5, 7],   # b12 [19.85]
    [6, 7],   # b13 [17.45]
])
# Visiting order: b0 b6 b5 b10 b2 b3 b1 b9 b8 b7 b11 b13 b4 b12.


def _fig2_lengths():
    return np.linalg.norm(FIG2_POINTS[FIG2_PAIRS[:, 1]] - FIG2_POINTS[FIG2_PAIRS[:, 0]], axis=1)


def test_figure2_triangulation_is_the_delaunay_one():
    simplices = Delaunay(FIG2_POINTS).simplices
    edges = np.concatenate([simplices[:, [0, 1]], simplices[:, [0, 2]], simplices[:, [1, 2]]])
    assert np.unique(np.sort(edges, axis=1), axis=0).tolist() == FIG2_PAIRS.tolist()
    d2 = np.sum((FIG2_POINTS[FIG2_PAIRS[:, 1]] - FIG2_POINTS[FIG2_PAIRS[:, 0]]) ** 2, axis=1)
    np.testing.assert_allclose(d2, [4.45, 10.25, 9.62, 10.10, 18.85, 7.93, 6.10, 12.37, 11.86,
                                    10.37, 8.45, 13.84, 19.85, 17.45])


def test_figure2_example_without_map():
    # Level 0: b0 (0,1) joins, b6 (2,5) joins, b5 (2,4) no, b10 (4,6) joins; every later bond
    #   touches 0, 1, 2, 4, 5 or 6. Elements 3 and 7 stay single.
    # Level 1: clusters A={0,1} B={2,5} C={4,6} D={3} E={7}.
    #   b5 (2,4) matches B-C -> b5, b9 (4,5) get 1.  b2 (1,2) A-B: B taken, wait.
    #   b3 (1,3) matches A-D -> b3, b1 (0,3) get 1.  b8, b7 (D-C), b11, b13 (C-E), b4 (A-C),
    #   b12 (B-E) all touch a matched cluster: wait.
    # Level 2: clusters AD={0,1,3} BC={2,4,5,6} E={7}.
    #   b2 matches AD-BC -> b2, b8, b7, b4 get 2.  b11, b13, b12 (BC-E) wait.
    # Level 3: b11 matches {0..6}-{7} -> b11, b12, b13 get 3.  H = 3 = log2(8).
    levels = bond_levels(FIG2_PAIRS, _fig2_lengths(), 8)
    assert levels.tolist() == [0, 1, 2, 1, 2, 1, 0, 2, 2, 1, 0, 3, 3, 3]


def test_figure2_example_with_map():
    # Hard region y < 2.5 (by bond midpoint): b0, b1, b2, b3, b4, b6 are hard -> level 0, and
    # they connect elements 0-5 into one hard piece P. Clusters for level 1: P, {6}, {7}.
    # Level 1: b5 (2,4), b9 (4,5), b7 (3,4) lie inside P: first free level, 1.
    #   b10 (4,6) matches P-{6} -> b10 and b8 (3,6) get 1.  b11 (4,7) P-{7} wait,
    #   b13 (6,7) {6}-{7} wait ({6} is matched), b12 (5,7) wait.
    # Level 2: clusters {0..6}, {7}: b11, b12, b13 -> 2.
    mid = (FIG2_POINTS[FIG2_PAIRS[:, 0]] + FIG2_POINTS[FIG2_PAIRS[:, 1]]) / 2
    hard = mid[:, 1] < 2.5
    assert np.flatnonzero(hard).tolist() == [0, 1, 2, 3, 4, 6]
    levels = bond_levels(FIG2_PAIRS, _fig2_lengths(), 8, hard)
    assert levels.tolist() == [0, 0, 0, 0, 0, 1, 0, 1, 1, 1, 1, 2, 2, 2]


def test_ties_broken_by_bond_index():
    # Path 0-1-2-3, all lengths equal, so only the bond index orders the visit.
    # Listed (0,1), (1,2), (2,3): level 0 takes b0 and b2; b1 joins {0,1}-{2,3} at level 1.
    equal = np.ones(3)
    assert bond_levels(np.array([[0, 1], [1, 2], [2, 3]]), equal, 4).tolist() == [0, 1, 0]
    # Listed (1,2), (0,1), (2,3): level 0 takes b0 = (1,2) only; level 1: clusters {0} {1,2} {3},
    # b1 matches {0}-{1,2}, b2 ({1,2}-{3}) waits; level 2: b2.
    assert bond_levels(np.array([[1, 2], [0, 1], [2, 3]]), equal, 4).tolist() == [0, 1, 2]
    # A tie means "same as if the lower index were a hair shorter".
    assert bond_levels(np.array([[1, 2], [0, 1], [2, 3]]), [1.0, 1.0 + 1e-12, 1.0 + 2e-12], 4).tolist() \
        == [0, 1, 2]


def test_ties_on_random_graph_equal_stable_ranks():
    _, pairs, lengths = delaunay_graph(400, seed=3)
    coarse = np.round(lengths, 2)                               # many ties
    assert len(np.unique(coarse)) < len(coarse) // 5
    ranks = np.empty(len(coarse))
    ranks[np.argsort(coarse, kind="stable")] = np.arange(len(coarse))
    np.testing.assert_array_equal(bond_levels(pairs, coarse, 400), bond_levels(pairs, ranks, 400))


def test_duplicate_bond_is_not_level0_and_takes_first_free_level():
    # b0 (0,1) 1, b1 (1,2) 2, b2 (0,1) 3 (a duplicate of b0).
    # Level 0: b0 joins; b1 no (1 taken); b2 no (0 and 1 taken: level 0 stays a matching).
    # Level 1: clusters {0,1} {2}: b1 matches them -> 1; b2 lies inside {0,1} -> first free level 1.
    levels = bond_levels(np.array([[0, 1], [1, 2], [0, 1]]), [1.0, 2.0, 3.0], 3)
    assert levels.tolist() == [0, 1, 1]


def test_disconnected_graph_and_isolated_elements():
    # Components 0-1-2 (b0 (0,1) 1, b1 (1,2) 2) and 4-5 (b2 (4,5) 5); elements 3 and 6 unbonded.
    # Level 0: b0, b2. Level 1: b1 ({0,1}-{2}). Nothing ever joins the two components.
    levels = bond_levels(np.array([[0, 1], [1, 2], [4, 5]]), [1.0, 2.0, 5.0], 7)
    assert levels.tolist() == [0, 1, 0]


def test_monotone_chain_levels_are_trailing_zeros():
    # Chain with lengths increasing along it: bond i gets level = trailing zero bits of i + 1
    # (level 0 takes the even bonds, level 1 every other odd one, ...). 2^15 - 1 bonds: H = 14.
    # This is also the worst case for the vectorised matching (one locally dominant bond per round).
    m = 2 ** 15 - 1
    pairs = np.stack([np.arange(m), np.arange(1, m + 1)], axis=1)
    start = time.perf_counter()
    levels = bond_levels(pairs, np.arange(m, dtype=float), m + 1)
    elapsed = time.perf_counter() - start
    i = np.arange(1, m + 1)
    expected = np.zeros(m, dtype=np.int64)
    while np.any(i % 2 == 0):
        even = i % 2 == 0
        expected[even] += 1
        i[even] //= 2
    np.testing.assert_array_equal(levels, expected)
    assert levels.max() == 14
    assert elapsed < 2.0, f"monotone chain of {m} bonds took {elapsed:.2f} s"


def test_empty_and_trivial_inputs():
    assert bond_levels(np.zeros((0, 2), dtype=int), np.zeros(0), 0).shape == (0,)
    assert bond_levels([], [], 5).shape == (0,)
    assert bond_levels([[0, 1]], [0.5], 2).tolist() == [0]
    assert bond_levels([[0, 1]], [0.5], 2, hard=np.array([True])).tolist() == [0]
    assert bond_levels([[0, 1]], [0.0], 2, hard=np.array([False])).tolist() == [0]


def test_hard_mask_all_true_and_all_false():
    lengths = _fig2_lengths()
    assert bond_levels(FIG2_PAIRS, lengths, 8, np.ones(14, bool)).tolist() == [0] * 14
    np.testing.assert_array_equal(bond_levels(FIG2_PAIRS, lengths, 8, np.zeros(14, bool)),
                                  bond_levels(FIG2_PAIRS, lengths, 8))


# ----------------------------------------------------------------------------------------------
# Random 3-D Delaunay graphs

def test_random_delaunay_invariants(graph3d):
    pts, pairs, lengths = graph3d
    n = len(pts)
    start = time.perf_counter()
    levels = bond_levels(pairs, lengths, n)
    elapsed = time.perf_counter() - start
    assert levels.shape == (len(pairs),) and levels.min() == 0
    check_level0_matching(pairs, levels, n)
    check_cluster_matchings(pairs, levels, n, start=1)
    big_h = levels.max()
    assert np.log2(n) - 2 <= big_h <= np.log2(n) + 4, f"H = {big_h} for N = {n}"
    assert np.all(np.bincount(levels) > 0), "an empty level below H"
    assert elapsed < 0.5, f"{len(pairs)} bonds took {elapsed:.3f} s"


def test_random_delaunay_with_map_invariants(graph3d):
    pts, pairs, lengths = graph3d
    n = len(pts)
    mid = (pts[pairs[:, 0]] + pts[pairs[:, 1]]) / 2
    hard = mid[:, 0] < 0.3
    levels = bond_levels(pairs, lengths, n, hard)
    assert np.all(levels[hard] == 0)
    assert np.all(levels[~hard] >= 1)
    check_cluster_matchings(pairs, levels, n, start=1)
    # Level 1 treats the connected hard slab (x < 0.3) as ONE cluster: the level-1 bonds leaving
    # it all go to a single partner cluster, although the slab has hundreds of neighbours.
    lab = cluster_labels(pairs, levels, n, 1)
    slab = np.bincount(lab).argmax()
    touches = (lab[pairs[:, 0]] == slab) != (lab[pairs[:, 1]] == slab)
    neighbours = np.unique(np.where(lab[pairs[:, 0]] == slab, lab[pairs[:, 1]], lab[pairs[:, 0]])[touches])
    assert len(neighbours) > 50
    partners = np.unique(np.where(lab[pairs[:, 0]] == slab, lab[pairs[:, 1]], lab[pairs[:, 0]])[touches & (levels == 1)])
    assert len(partners) == 1


def on_cpu_kernel(on_cpu):
    """numpy's loop over the levels, or the Taichi kernel's (sim/fracture/grouping_kernels.py)."""
    if on_cpu:
        from sim.runtime import current_arch, init_taichi
        if current_arch() != "x64":
            init_taichi("cpu")
    return on_cpu


@pytest.mark.parametrize("on_cpu", [False, True], ids=["numpy", "taichi"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fast_equals_reference_on_delaunay(seed, on_cpu):
    pts, pairs, lengths = delaunay_graph(2000 if seed == 0 else 300, seed=seed, dim=3 if seed < 2 else 2)
    n = len(pts)
    if seed == 1:
        lengths = np.round(lengths, 2)                           # ties
    mid = (pts[pairs[:, 0]] + pts[pairs[:, 1]]) / 2
    for hard in (None, mid[:, 0] < 0.3, np.zeros(len(pairs), bool)):
        np.testing.assert_array_equal(bond_levels(pairs, lengths, n, hard, on_cpu=on_cpu_kernel(on_cpu)),
                                      reference_levels(pairs, lengths, n, hard))


@pytest.mark.parametrize("on_cpu", [False, True], ids=["numpy", "taichi"])
def test_fast_equals_reference_on_random_multigraphs(on_cpu):
    # Arbitrary graphs: duplicates, many ties, disconnected parts, hard bonds anywhere.
    on_cpu_kernel(on_cpu)
    rng = np.random.default_rng(11)
    for trial in range(40):
        n = int(rng.integers(2, 40))
        m = int(rng.integers(1, 120))
        a = rng.integers(0, n, m)
        b = (a + rng.integers(1, n, m)) % n                      # never a == b
        pairs = np.stack([a, b], axis=1)
        lengths = rng.integers(0, 6, m).astype(float) if trial % 2 else rng.random(m)
        hard = None if trial % 3 == 0 else rng.random(m) < rng.random() * 0.6
        np.testing.assert_array_equal(bond_levels(pairs, lengths, n, hard, on_cpu=on_cpu),
                                      reference_levels(pairs, lengths, n, hard), err_msg=f"trial {trial}")


def test_paper_wall_matches_reference():
    from sim import Scene, build_model
    md = build_model(Scene(), with_cells=False)
    pairs, lengths, n = md.bond_pairs, md.bond_rest_length, md.n_elements
    assert n == 2048
    levels = bond_levels(pairs, lengths, n)
    np.testing.assert_array_equal(levels, reference_levels(pairs, lengths, n))
    check_level0_matching(pairs, levels, n)
    assert np.log2(n) <= levels.max() <= np.log2(n) + 4


# ----------------------------------------------------------------------------------------------
# Strength from level (eq. 1)

def test_strength_endpoints_and_values():
    levels = np.array([0, 1, 2, 3, 4])
    p = strength_from_levels(levels)                            # p0 = 1, pH = 0.001, n = 30
    assert p[0] == 1.0 and p[4] == pytest.approx(0.001, abs=1e-15)
    # p_2 = 1 - 0.999 * 0.5^30, p_3 = 1 - 0.999 * 0.75^30
    assert p[2] == pytest.approx(0.9999999990696088, abs=1e-15)
    assert p[3] == pytest.approx(0.9998215964919202, abs=1e-13)
    # p_1 = 1 - 0.999 * 0.25^30 = 1 - 8.7e-19 rounds to exactly 1.0 in double precision.
    assert p[1] == 1.0
    assert np.all(np.diff(p) <= 0) and np.all(np.diff(p[1:]) < 0)


def test_strength_small_n_makes_every_level_above_zero_weak():
    levels = np.array([0, 1, 2, 3, 4])
    p = strength_from_levels(levels, n=0.001)
    # p_h = 1 - 0.999 * (h/4)^0.001: ~pH for every h > 0, only level 0 stays hard.
    np.testing.assert_allclose(p, [1.0, 0.0023839485650721803, 0.0016922141025379478,
                                   0.0012873530552363066, 0.001], rtol=1e-9)
    p30 = strength_from_levels(levels, n=30.0)
    assert np.all(p[1:4] < 0.003) and np.all(p30[1:4] > 0.999)
    assert np.all(np.diff(p) < 0)


def test_strength_constant_and_degenerate():
    levels = np.array([0, 3, 1, 2, 3])
    np.testing.assert_array_equal(strength_from_levels(levels, p0=0.4, pH=0.4), np.full(5, 0.4))
    np.testing.assert_array_equal(strength_from_levels(np.zeros(4, dtype=int), p0=0.7), np.full(4, 0.7))
    assert strength_from_levels(np.zeros(0, dtype=int)).shape == (0,)
    p = strength_from_levels(levels, p0=2.0, pH=0.5, n=1.0)     # linear in h / H
    np.testing.assert_allclose(p, [2.0, 0.5, 1.5, 1.0, 0.5])
    assert strength_from_levels(levels).dtype == np.float64


def test_strength_from_real_levels_is_monotone(graph3d):
    pts, pairs, lengths = graph3d
    levels = bond_levels(pairs, lengths, len(pts))
    p = strength_from_levels(levels)
    order = np.argsort(levels, kind="stable")
    assert np.all(np.diff(p[order]) <= 0)
    assert p[levels == 0].min() == 1.0 and p[levels == levels.max()].max() == pytest.approx(0.001)


# ----------------------------------------------------------------------------------------------
# Bad input

@pytest.mark.parametrize("args, match", [
    (([[0, 2]], [1.0], 2), r"index elements 0\.\.1"),
    (([[-1, 1]], [1.0], 2), r"bond 0 is \[-1, 1\]"),
    (([[0, 1, 2]], [1.0], 3), r"shape \(M, 2\)"),
    (([[0, 1], [1, 2]], [1.0], 3), r"bond_lengths must have shape \(2,\)"),
    (([[0, 1]], [-0.5], 2), r"bond_lengths must be >= 0"),
    (([[0, 1]], [np.nan], 2), r"finite"),
    (([[0.0, 1.0]], [1.0], 2), r"integer element indices"),
    (([[1, 1]], [1.0], 2), r"joins element 1 to itself"),
    (([[0, 1]], [1.0], -1), r"n_elements must be >= 0"),
    (([[0, 1]], [1.0], 2.5), r"n_elements must be an integer"),
])
def test_bond_levels_bad_input(args, match):
    with pytest.raises(ValueError, match=match):
        bond_levels(*args)


def test_bond_levels_bad_hard_mask():
    with pytest.raises(ValueError, match=r"hard must have shape \(2,\)"):
        bond_levels([[0, 1], [1, 2]], [1.0, 2.0], 3, hard=np.array([True]))
    with pytest.raises(ValueError, match="boolean"):
        bond_levels([[0, 1], [1, 2]], [1.0, 2.0], 3, hard=np.array([1, 0]))


def test_strength_bad_input():
    with pytest.raises(ValueError, match="levels must be >= 0"):
        strength_from_levels([0, -1, 2])
    with pytest.raises(ValueError, match="integers"):
        strength_from_levels([0, 0.5])
    with pytest.raises(ValueError, match="n must be"):
        strength_from_levels([0, 1], n=0.0)
    with pytest.raises(ValueError, match="p0 must be"):
        strength_from_levels([0, 1], p0=float("nan"))
    with pytest.raises(ValueError, match="pH must be"):
        strength_from_levels([0, 1], pH=-1.0)
