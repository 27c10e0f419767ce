"""Hierarchical grouping of the gap springs and the per-bond strength it gives (paper 3.2, section 4).

numpy/scipy, and for big walls on a CPU the loop over the levels as one Taichi kernel
(sim/fracture/grouping_kernels.py, the same levels). docs/method.md §8 and §10 state the method; this module fixes
every rule that the paper leaves open, so the result is unique for any input:

* **Visiting order.** Bonds are visited from shortest to longest, ties by bond index (the order of
  a stable sort of `bond_lengths`). This one order is used at every level.
* **Level 0 without a map** (figure 2(b)): a bond joins level 0 when neither of its two elements is
  already joined by a level-0 bond (greedy matching of elements by length). Level 0 is therefore a
  matching of elements: a second bond between the same two elements (a duplicate) does not join it.
* **Level h > 0** (figure 2(c)-(e)): the clusters are the connected components of the elements
  through the bonds of levels < h. Among the still-unassigned bonds, in the visiting order:

  - a bond whose two elements already share a cluster takes level h (the "first free level" of
    docs/method.md §10, rule 3: it can be given no lower level, and h is the level being built). Without a map
    this only happens to duplicate bonds; with a map it happens to a brittle bond whose two ends lie
    in the same hard piece;
  - a bond joining clusters A != B, neither of which has been matched at this level, matches A with
    B, and then every unassigned bond between A and B takes level h;
  - a bond touching a cluster already matched at this level waits for a higher level.

  The first inter-cluster bond of a level always matches, so every level assigns at least one bond
  and the loop ends with every bond at a level >= 0.
* **With a map** (`hard` has at least one True entry, docs/method.md §10): every hard bond is level
  0; their connected pieces (plus every other element on its own) are the clusters for level 1, and
  the remaining bonds are grouped from level 1 up by the level-h rule above (so a level-1 bond may
  be the second, third... bond between two hard pieces: they are grouped as clusters, not as
  elements). If `hard` is all False, the result is the same as with no map (levels start at 0);
  if it is all True, every bond is level 0 and H = 0.
* **H.** Each level roughly halves the number of clusters until a few big clusters are left.
  After that, H grows by one for each small cluster still waiting to be matched, because one big
  cluster can absorb only one of them per level: the paper wall (2048 elements) gives H = 14
  (log2 N = 11); 130k random points in a cube give H = 42 (log2 N = 17), with only ~0.2 % of the
  bonds above level 17. The worst case is a star (H = its degree); the cost is O(M) per level.

Speed: one level is a few vectorised passes over the unassigned bonds. The sequential greedy
matching of one level is computed as rounds of "locally dominant" bonds (a bond that is the first
alive bond, in visiting order, at both of its clusters is exactly a bond the sequential pass would
accept; accept them all, drop every bond touching a matched cluster, repeat), which gives exactly
the sequential result. When a round makes little progress (a chain with monotone lengths) or few
bonds are left, the rest of the pass runs as a plain loop.
"""
from __future__ import annotations

import operator

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

__all__ = ["bond_levels", "hops_from", "shape_levels", "strength_from_levels"]

# The greedy pass of one level finishes in a Python loop once this few bonds are alive, or once a
# vectorised round removed less than _MIN_PROGRESS of the alive bonds.
_SEQUENTIAL_BELOW = 48
_MIN_PROGRESS = 0.1


def _check_inputs(bond_pairs, bond_lengths, n_elements, hard):
    try:
        n = operator.index(n_elements)
    except TypeError:
        raise ValueError(f"n_elements must be an integer, got {n_elements!r}") from None
    if n < 0:
        raise ValueError(f"n_elements must be >= 0, got {n}")
    pairs = np.asarray(bond_pairs)
    if pairs.size == 0:
        pairs = pairs.reshape(0, 2)
        if pairs.dtype.kind not in "iu":
            pairs = pairs.astype(np.int64)
    if pairs.ndim != 2 or pairs.shape[1] != 2:
        raise ValueError(f"bond_pairs must have shape (M, 2), got {pairs.shape}")
    if pairs.dtype.kind not in "iu":
        raise ValueError(f"bond_pairs must hold integer element indices, got dtype {pairs.dtype}")
    m = pairs.shape[0]
    lengths = np.asarray(bond_lengths)
    if lengths.shape != (m,):
        raise ValueError(f"bond_lengths must have shape ({m},) to match bond_pairs, got {lengths.shape}")
    if m and lengths.dtype.kind not in "iuf":
        raise ValueError(f"bond_lengths must be real numbers, got dtype {lengths.dtype}")
    lengths = lengths.astype(np.float64, copy=False)
    if m:
        if not np.all(np.isfinite(lengths)):
            raise ValueError("bond_lengths must be finite (found NaN or inf)")
        if lengths.min() < 0:
            raise ValueError(f"bond_lengths must be >= 0, found {lengths.min()!r} "
                             f"at bond {int(np.argmin(lengths))}")
        lo, hi = pairs.min(), pairs.max()
        if lo < 0 or hi >= n:
            bad = int(np.flatnonzero((pairs < 0).any(axis=1) | (pairs >= n).any(axis=1))[0])
            raise ValueError(f"bond_pairs must index elements 0..{n - 1} (n_elements={n}); "
                             f"bond {bad} is {pairs[bad].tolist()}")
        loops = pairs[:, 0] == pairs[:, 1]
        if loops.any():
            bad = int(np.flatnonzero(loops)[0])
            raise ValueError(f"bond {bad} joins element {int(pairs[bad, 0])} to itself")
    pairs = pairs.astype(np.intp, copy=False)
    if hard is not None:
        hard = np.asarray(hard)
        if hard.shape != (m,):
            raise ValueError(f"hard must have shape ({m},) to match bond_pairs, got {hard.shape}")
        if m and hard.dtype != np.bool_:
            raise ValueError(f"hard must be a boolean mask, got dtype {hard.dtype}")
        hard = hard.astype(bool, copy=False)
    return pairs, lengths, n, hard


def _visit_order(lengths: np.ndarray) -> np.ndarray:
    """Bond indices shortest first, ties by index: the permutation of a stable argsort.

    A quicksort plus an exact fix-up of the tied runs, which is faster than a stable sort here.
    """
    order = np.argsort(lengths)
    sorted_len = lengths[order]
    tie = sorted_len[1:] == sorted_len[:-1]
    if tie.any():
        in_tie = np.zeros(len(order), dtype=bool)
        in_tie[1:] |= tie
        in_tie[:-1] |= tie
        at = np.flatnonzero(in_tie)
        run = np.concatenate(([0], np.cumsum(~tie)))[at]
        sub = order[at]
        order[at] = sub[np.lexsort((sub, run))]
    return order


def _sequential_match(pos, u, v):
    """Greedy matching in the given order, for bonds whose clusters are all still unmatched."""
    taken = set()
    won = []
    for p, a, b in zip(pos.tolist(), u.tolist(), v.tolist()):
        if a not in taken and b not in taken:
            taken.add(a)
            taken.add(b)
            won.append(p)
    return np.asarray(won, dtype=np.intp)


def _greedy_match(ca: np.ndarray, cb: np.ndarray, n_clusters: int) -> np.ndarray:
    """Positions of the bonds that match two clusters when bonds are visited in array order.

    ca[i] != cb[i] are the clusters (0..n_clusters-1) of bond i. A bond matches its clusters when
    neither is matched yet. Returns the matching bonds' positions, ascending.
    """
    m = ca.size
    pos = np.arange(m, dtype=np.intp)
    u, v = ca, cb
    matched = np.zeros(n_clusters, dtype=bool)
    won = []
    while pos.size:
        k = pos.size
        if k <= _SEQUENTIAL_BELOW:
            won.append(_sequential_match(pos, u, v))
            break
        # first[c]: the earliest alive bond at cluster c; a bond first at both ends is accepted.
        first = np.full(n_clusters, m, dtype=np.intp)
        np.minimum.at(first, u, pos)
        np.minimum.at(first, v, pos)
        win = (np.take(first, u) == pos) & (np.take(first, v) == pos)
        w = np.compress(win, pos)
        won.append(w)
        matched[np.compress(win, u)] = True
        matched[np.compress(win, v)] = True
        alive = ~(np.take(matched, u) | np.take(matched, v))
        pos, u, v = np.compress(alive, pos), np.compress(alive, u), np.compress(alive, v)
        if pos.size > (1.0 - _MIN_PROGRESS) * k:
            won.append(_sequential_match(pos, u, v))
            break
    out = np.concatenate(won) if won else np.zeros(0, dtype=np.intp)
    out.sort()
    return out


def bond_levels(bond_pairs, bond_lengths, n_elements, hard=None, on_cpu: bool | None = None) -> np.ndarray:
    """Hierarchy level h_i >= 0 of every bond (paper 3.2 and section 4; docs/method.md §8 and §10).

    bond_pairs: (M, 2) integer element indices (in 0..n_elements-1, no bond from an element to
    itself); bond_lengths: (M,) finite, >= 0 (the rest lengths); hard: None, or an (M,) boolean
    mask of the bonds in the brittleness map's hard region (their midpoints).

    Returns an int64 array (M,). The exact rules (visiting order, ties, the map, bonds inside a
    cluster) are in the module docstring. Raises ValueError on malformed input. `on_cpu`: the
    loop over the levels as a Taichi kernel (the same levels; None: where Taichi runs on a CPU,
    for walls from sim.runtime.CPU_KERNELS_MIN_ELEMENTS elements).
    """
    pairs, lengths, n, hard = _check_inputs(bond_pairs, bond_lengths, n_elements, hard)
    m = len(pairs)
    levels = np.full(m, -1, dtype=np.int64)
    if m == 0:
        return levels
    order = _visit_order(lengths)
    if hard is not None and hard.any():
        levels[hard] = 0
        hp = pairs[hard]
        graph = coo_matrix((np.ones(len(hp), dtype=np.int8), (hp[:, 0], hp[:, 1])), shape=(n, n))
        _, labels = connected_components(graph, directed=False)
        rem = order[~hard[order]]
        ca, cb = labels[pairs[rem, 0]], labels[pairs[rem, 1]]
        h, by_element = 1, False
    else:
        rem = order
        ca, cb = pairs[rem, 0], pairs[rem, 1]
        h, by_element = 0, True
    if rem.size == 0:
        return levels
    nc = max(n, 1)
    if on_cpu is None:
        from sim.runtime import cpu_kernels_for
        on_cpu = cpu_kernels_for(n)
    if on_cpu:  # the same loop in one compiled pass per level (sim/fracture/grouping_kernels.py)
        from sim.fracture.grouping_kernels import bond_levels_on_cpu
        bond_levels_on_cpu(rem, ca, cb, h, by_element, nc, levels)
        return levels
    while True:
        inside = ca == cb
        if inside.any():
            levels[rem[inside]] = h
            keep = np.flatnonzero(~inside)
            rem, ca, cb = np.take(rem, keep), np.take(ca, keep), np.take(cb, keep)
            if rem.size == 0:
                break
        won = _greedy_match(ca, cb, nc)
        wa, wb = np.take(ca, won), np.take(cb, won)
        if by_element:
            got = np.zeros(rem.size, dtype=bool)
            got[won] = True
        else:
            partner = np.full(nc, -1, dtype=np.intp)
            partner[wa] = wb
            partner[wb] = wa
            got = np.take(partner, ca) == cb
        levels[np.compress(got, rem)] = h
        keep = np.flatnonzero(~got)
        if keep.size == 0:
            break
        # Merge each matched pair into one cluster (cluster ids stay in 0..nc-1).
        merged = np.arange(nc, dtype=np.intp)
        merged[wb] = wa
        rem = np.take(rem, keep)
        ca = np.take(merged, np.take(ca, keep))
        cb = np.take(merged, np.take(cb, keep))
        h += 1
        by_element = False
    return levels


def strength_from_levels(levels, p0: float = 1.0, pH: float = 0.001, n: float = 30.0) -> np.ndarray:
    """Strength coefficient of each bond from its level (paper eq. 1, figure 3; docs/method.md §9).

    p_i = p0 + (pH - p0) * (h_i / H)^n with H = levels.max(): level 0 gets p0 (hardest), level H
    gets pH. If H == 0 (one level, or no bonds) every bond gets p0. p0 and pH must be finite and
    >= 0, n finite and > 0. Returns a float64 array shaped like `levels`.
    """
    lv = np.asarray(levels)
    if lv.size and lv.dtype.kind not in "iu":
        if lv.dtype.kind != "f" or not np.all(np.isfinite(lv)) or np.any(lv != np.round(lv)):
            raise ValueError(f"levels must be integers, got dtype {lv.dtype}")
    for name, val in (("p0", p0), ("pH", pH)):
        if not np.isfinite(val) or val < 0:
            raise ValueError(f"{name} must be finite and >= 0, got {val!r}")
    if not np.isfinite(n) or n <= 0:
        raise ValueError(f"n must be finite and > 0, got {n!r}")
    lv = lv.astype(np.float64)
    if lv.size and lv.min() < 0:
        raise ValueError(f"levels must be >= 0, found {lv.min():g}")
    top = lv.max() if lv.size else 0.0
    if top == 0:
        return np.full(lv.shape, float(p0))
    return p0 + (pH - p0) * (lv / top) ** n


def hops_from(seeds, bond_pairs, n_elements, limit: int) -> np.ndarray:
    """Fewest bonds from each element to a seed element (0 on the seeds), capped at `limit`."""
    pairs = np.asarray(bond_pairs, dtype=np.intp).reshape(-1, 2)
    hops = np.full(n_elements, limit, dtype=np.int64)
    reached = np.asarray(seeds, dtype=bool).copy()
    hops[reached] = 0
    for k in range(1, limit):
        a, b = reached[pairs[:, 0]], reached[pairs[:, 1]]
        front = np.zeros(n_elements, dtype=bool)
        front[pairs[a & ~b, 1]] = True
        front[pairs[b & ~a, 0]] = True
        if not front.any():
            break
        hops[front] = k
        reached |= front
    return hops


def shape_levels(bond_pairs, bond_lengths, n_elements, hard_elements, piece_level: int = 6,
                 ring_level: int = 2) -> np.ndarray:
    """Levels of the "shape" grouping (`fracture.grouping = "shape"`; docs/method.md §14 says how it departs
    from the paper, docs/fracture.md has a worked example and the measurements behind it).

    The paper's map rule (`bond_levels` with the hard bonds at level 0) puts the hard shape's
    outline at the lowest levels (0-1 on the silhouette), which eq. 1 with n = 30 leaves as strong as
    the shape itself:
    the shape is not cut out. This rule keeps the paper's hierarchy but decides which bonds reach
    the top level H = L + 1 (L = piece_level), the only level eq. 1 with a large n makes weak:

    * level 0: bonds whose two elements are both hard (centre on a hard pixel): the shape;
    * levels 1..L: the paper's hierarchy (`bond_levels`, no map) of the bonds between two brittle
      elements, stopped at level L: its clusters are the brittle region's pieces, of the many
      sizes the greedy matching leaves (up to about 2^L elements);
    * the ring: a brittle bond with an end bonded to the shape keeps its level only up to
      R = ring_level (R < L), so the ring of elements around the shape breaks into small bits
      (up to about 2^R elements) and no large piece wedges in the shape's pockets or leans on it;
    * level H: the outline (hard to brittle bonds) and every brittle bond above its limit (the
      cracks between pieces).

    So the outline and the cracks break first, the pieces fall as pieces and the shape stands.
    hard_elements: (N,) bool. Without any hard element (or without any brittle one) this is the
    paper's hierarchy `bond_levels` itself. Returns an int64 array (M,).
    """
    pairs, lengths, n, _ = _check_inputs(bond_pairs, bond_lengths, n_elements, None)
    hard = np.asarray(hard_elements, dtype=bool)
    if hard.shape != (n,):
        raise ValueError(f"hard_elements must have shape ({n},), got {hard.shape}")
    for name, val in (("piece_level", piece_level), ("ring_level", ring_level)):
        if isinstance(val, bool) or operator.index(val) < 0:
            raise ValueError(f"{name} must be a whole number >= 0, got {val!r}")
    if not hard.any() or hard.all():
        return bond_levels(pairs, lengths, n)
    ha, hb = hard[pairs[:, 0]], hard[pairs[:, 1]]
    top = int(piece_level) + 1
    levels = np.full(len(pairs), top, dtype=np.int64)   # the outline, and cracks
    levels[ha & hb] = 0
    brittle = ~ha & ~hb
    if brittle.any():
        sub = bond_levels(pairs[brittle], lengths[brittle], n) + 1
        hops = hops_from(hard, pairs, n, 2)
        near = np.minimum(hops[pairs[brittle, 0]], hops[pairs[brittle, 1]]) < 2
        limit = np.where(near, min(int(ring_level), top - 1), top - 1)
        levels[brittle] = np.where(sub <= limit, sub, top)
    return levels
