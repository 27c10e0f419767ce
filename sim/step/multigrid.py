"""The static solve's aggregation multigrid, set up from pyamg's parts.

pyamg's `smoothed_aggregation_solver` takes the strength of connection, the aggregates, the
tentative prolongators and the Galerkin products R A P in one call, and the static solve needs a
hierarchy for each round of its contact active set (sim/step/equilibrium.py). A round changes K
(the pressed contacts join it) but not which elements belong together, so `Multigrid` takes the
aggregates and prolongators once, from the first K, and each later `hierarchy` only makes the
coarse operators again (and pyamg its coarse factorisation). The 10^6 wall's static solve, old
and new alternating in one process: 60.3 / 62.3 -> 59.8 / 57.1 s, the same iterations (6 + 9).
Its R A P takes ~2.2 s in either order, and longer with its rows split between two threads
(A P: 2.1-2.9 s against 1.7-1.8 s; their page faults), so it runs on one.

The options are the ones `AMG_OPTIONS` gives pyamg: symmetric strength (theta = 0), standard
aggregation, the rigid modes as candidates as they are, unsmoothed prolongation, R = P^T.
"""
from __future__ import annotations

import numpy as np

# pyamg's own cap on the number of levels
MAX_LEVELS = 10


class Multigrid:
    """Aggregates and tentative prolongators of a scaled 6 x 6 block K (scipy BSR), level by level
    down to `max_coarse` aggregates, as pyamg would take them; `hierarchy` makes a pyamg
    MultilevelSolver of any K of the same wall with them."""

    def __init__(self, matrix, modes, max_coarse: int):
        from pyamg.aggregation import fit_candidates, standard_aggregation
        from pyamg.strength import symmetric_strength_of_connection
        self.prolongations, self.restrictions = [], []
        self._first = [matrix]  # this K's coarse operators, for the first hierarchy (made of this K)
        a, b = matrix, np.asarray(modes, dtype=np.float64)
        while len(self.prolongations) + 1 < MAX_LEVELS and a.shape[0] // a.blocksize[0] > max_coarse:
            aggregates, _ = standard_aggregation(symmetric_strength_of_connection(a))
            p, b = fit_candidates(aggregates, b)
            r = p.T.tobsr()
            self.prolongations.append(p)
            self.restrictions.append(r)
            a = r @ (a @ p)
            self._first.append(a)

    def hierarchy(self, matrix, presmoother, postsmoother, coarse_solver):
        """A MultilevelSolver of `matrix` on these aggregates, with pyamg's smoothers as named (per
        level, as `change_smoothers` takes them) and `coarse_solver` (pyamg's form, e.g.
        ("splu", {...})). The first call is for the K the aggregates came from, unchanged: it
        takes the coarse operators made with them; later calls make them anew."""
        from pyamg.multilevel import MultilevelSolver
        from pyamg.relaxation.smoothing import change_smoothers
        operators, self._first = self._first, None
        levels, a = [], matrix
        for depth, (p, r) in enumerate(zip(self.prolongations, self.restrictions)):
            level = MultilevelSolver.Level()
            level.A, level.P, level.R = a, p, r
            a.symmetry = "hermitian"
            levels.append(level)
            a = operators[depth + 1] if operators else r @ (a @ p)
        level = MultilevelSolver.Level()
        level.A = a
        a.symmetry = "hermitian"
        levels.append(level)
        ml = MultilevelSolver(levels, coarse_solver=coarse_solver)
        change_smoothers(ml, presmoother, postsmoother)
        return ml
