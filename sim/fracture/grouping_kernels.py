"""`bond_levels`' loop over the levels (sim/fracture/grouping.py) as one serial Taichi kernel on a
CPU: the same rules step by step, integers only, so the same levels to the bit.

numpy pays a few vectorised passes per level, and a wall long in one direction has thousands of
levels: a small cluster waits a level for each one matched before it along the wall (the 244 m
wall of 10^6 elements: its highest level is 2617; 13-16.5 s). Here a level costs one pass over the bonds left.
"""

import numpy as np
import taichi as ti

int_array = ti.types.ndarray(dtype=ti.i32, ndim=1)
level_array = ti.types.ndarray(dtype=ti.i64, ndim=1)


@ti.kernel
def _levels(rem: int_array, ca: int_array, cb: int_array, count: ti.i32, first_level: ti.i32, by_element: ti.i32,
            matched: int_array, partner: int_array, won_a: int_array, won_b: int_array, won_at: int_array,
            levels: level_array):
    """Levels from `first_level` for the bonds rem[:count] (in visiting order) between clusters
    ca, cb; `by_element`: the first level matches elements (only the matching bond joins it).
    matched, partner (per cluster) and won_at (per position) start at 0; won_a, won_b: scratch."""
    ti.loop_config(serialize=True)
    for _ in range(1):
        k, h, by_el = count, first_level, by_element
        while k > 0:
            j = 0
            for i in range(k):  # bonds inside one cluster take this level
                if ca[i] == cb[i]:
                    levels[rem[i]] = h
                else:
                    rem[j], ca[j], cb[j] = rem[i], ca[i], cb[i]
                    j += 1
            k = j
            wins = 0
            for i in range(k):  # greedy matching of clusters in visiting order
                a, b = ca[i], cb[i]
                if matched[a] == 0 and matched[b] == 0:
                    matched[a], matched[b] = 1, 1
                    partner[a], partner[b] = b, a
                    won_a[wins], won_b[wins] = a, b
                    won_at[i] = 1
                    wins += 1
            j = 0
            for i in range(k):  # the matched bonds (by element) or every bond of a matched pair take it
                a, b = ca[i], cb[i]
                got = won_at[i] == 1
                if by_el == 0:
                    got = matched[a] == 1 and partner[a] == b
                won_at[i] = 0
                if got:
                    levels[rem[i]] = h
                else:
                    rem[j], ca[j], cb[j] = rem[i], a, b
                    j += 1
            k = j
            for w in range(wins):  # a matched pair (a, b) is one cluster now, named a (as numpy's)
                matched[won_b[w]] = 2 + won_a[w]  # a redirect, read below and then cleared
            for i in range(k):
                if matched[ca[i]] >= 2:
                    ca[i] = matched[ca[i]] - 2
                if matched[cb[i]] >= 2:
                    cb[i] = matched[cb[i]] - 2
            for w in range(wins):
                matched[won_a[w]], matched[won_b[w]] = 0, 0
            h += 1
            by_el = 0


def bond_levels_on_cpu(rem, ca, cb, first_level: int, by_element: bool, n_clusters: int, levels: np.ndarray):
    """Fill `levels` (int64, by bond) for the bonds `rem` (visiting order) between clusters ca, cb,
    from `first_level` up, as `bond_levels`' loop does."""
    k = len(rem)
    rem, ca, cb = (np.array(a, dtype=np.int32) for a in (rem, ca, cb))  # worked on in place
    matched, partner = np.zeros(n_clusters, dtype=np.int32), np.zeros(n_clusters, dtype=np.int32)
    won_a, won_b, won_at = np.zeros(k, dtype=np.int32), np.zeros(k, dtype=np.int32), np.zeros(k, dtype=np.int32)
    _levels(rem, ca, cb, k, int(first_level), int(bool(by_element)), matched, partner, won_a, won_b, won_at, levels)
