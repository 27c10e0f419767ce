"""Contacts and the floor in the static solve: compression-only springs, found by an active set.

The packing leaves neighbours about 2r apart and the bottom band just on the floor; the wall's
sag presses many of them together. A solve of the bonds alone leaves those contact forces to the
dynamic settle, which needed its full 0.05 s (1449 steps) to damp them on a 10^5 wall and ~1200
steps on 10^4; with them in the solve (and the settle's Newton step) both are at rest after 100.

Linearised about the packing, a pair a, b with centre gap g0 = |x_b - x_a| - 2r and unit axis n
overlaps by -(g0 + n . (u_b - u_a)). While it overlaps, its spring energy k_c/2 (g0 + n . du)^2
adds k_c n n^T to the translation parts of the blocks aa, bb (and -k_c n n^T to ab, ba) and
-k_c g0 n to b's load (+ to a's). The floor: k_f on u_y and k_f (r - h0) up for an element whose
centre is h0 above it and which the solution presses in. Which springs press is found by solving
again from the last solution until the set stops changing (an active set). Only normal springs:
friction is left to the settle.

Candidates are the bonded pairs: a touching pair's diametral sphere holds no third centre of a
packing (Gabriel), so it is a Delaunay edge, and wall.max_length_factor >= 1 keeps it as a bond;
its four blocks are already in K's pattern, so the springs are added in place.
"""
from __future__ import annotations

import numpy as np

from sim.build.stiffness import sum_per_element

# candidates: bonded pairs whose centres are closer than 2r (1 + this), elements lower than
# r (1 + this) above the floor. The sag moves neighbours together by < 1e-4 m (10^5 wall) against
# a slack of 3.4e-4 m
CANDIDATE_SLACK = 0.01


def block_positions(matrix, rows, cols):
    """Indices into a BSR matrix's blocks of the blocks (rows[k], cols[k]); -1 where absent."""
    n = matrix.shape[0] // matrix.blocksize[0]
    row_of = np.repeat(np.arange(n, dtype=np.int64), np.diff(matrix.indptr))
    keys = row_of * n + matrix.indices  # sorted: rows in order, columns sorted within a row
    want = np.asarray(rows, dtype=np.int64) * n + cols
    at = np.minimum(np.searchsorted(keys, want), len(keys) - 1)
    return np.where(keys[at] == want, at, -1)


class ContactSprings:
    """The candidate contact and floor springs of a model, which of them are in the scaled system
    (`matrix` = D K D, D = diag(scale)), and their loads."""

    def __init__(self, model, matrix, scale):
        r, x0, n = model.elem_radius, model.elem_pos0, model.n_elements
        mat, floor = model.scene.material, model.scene.floor
        self.k_contact = mat.contact_stiffness_n_m
        self.scale = scale.reshape(n, 6)
        pairs = model.bond_pairs
        d = x0[pairs[:, 1]] - x0[pairs[:, 0]]
        dist = np.linalg.norm(d, axis=1)
        near = dist < 2.0 * r * (1.0 + CANDIDATE_SLACK)
        self.pairs, self.axis, self.gap0 = pairs[near], d[near] / dist[near, None], dist[near] - 2.0 * r
        a, b = self.pairs[:, 0], self.pairs[:, 1]
        self.at_ab, self.at_ba = block_positions(matrix, a, b), block_positions(matrix, b, a)
        in_pattern = (self.at_ab >= 0) & (self.at_ba >= 0)  # always, for bonds; kept for safety
        self.pairs, self.axis, self.gap0 = self.pairs[in_pattern], self.axis[in_pattern], self.gap0[in_pattern]
        self.at_ab, self.at_ba = self.at_ab[in_pattern], self.at_ba[in_pattern]
        self.at_diag = block_positions(matrix, np.arange(n), np.arange(n))
        self.k_floor = floor.stiffness_n_m if floor.enabled else 0.0
        height = x0[:, 1] - floor.height_m
        self.floor_elem = np.flatnonzero(height < r * (1.0 + CANDIDATE_SLACK)) if floor.enabled else np.zeros(0, np.int64)
        self.floor_gap0 = height[self.floor_elem] - r
        self.pair_on = np.zeros(len(self.pairs), dtype=bool)
        self.floor_on = np.zeros(len(self.floor_elem), dtype=bool)

    @property
    def count(self) -> int:
        """How many springs are active."""
        return int(self.pair_on.sum() + self.floor_on.sum())

    def pressed(self, u):
        """Which candidate pairs and floor contacts overlap at displacements u (N, 3)."""
        a, b = self.pairs[:, 0], self.pairs[:, 1]
        closing = np.einsum("mi,mi->m", self.axis, u[b] - u[a])
        return self.gap0 + closing < 0.0, self.floor_gap0 + u[self.floor_elem, 1] < 0.0

    def changes(self, pair_on, floor_on) -> int:
        """How many springs would change to make exactly these active."""
        return int((pair_on != self.pair_on).sum() + (floor_on != self.floor_on).sum())

    def update(self, matrix, pair_on, floor_on) -> int:
        """Make exactly these springs active in `matrix` (in place); returns how many changed."""
        for mask, sign in ((pair_on & ~self.pair_on, 1.0), (self.pair_on & ~pair_on, -1.0)):
            self._add_pairs(matrix, np.flatnonzero(mask), sign)
        for mask, sign in ((floor_on & ~self.floor_on, 1.0), (self.floor_on & ~floor_on, -1.0)):
            e = self.floor_elem[mask]
            matrix.data[self.at_diag[e], 1, 1] += sign * self.k_floor * self.scale[e, 1] ** 2
        changed = self.changes(pair_on, floor_on)
        self.pair_on, self.floor_on = pair_on.copy(), floor_on.copy()
        return changed

    def _add_pairs(self, matrix, which, sign):
        a, b = self.pairs[which, 0], self.pairs[which, 1]
        n_axis = self.axis[which]
        spring = sign * self.k_contact * n_axis[:, :, None] * n_axis[:, None, :]
        sa, sb = self.scale[a, :3], self.scale[b, :3]
        # each pair has its own ab and ba blocks; the diagonal blocks are shared: summed per element
        matrix.data[self.at_ab[which], :3, :3] -= spring * sa[:, :, None] * sb[:, None, :]
        matrix.data[self.at_ba[which], :3, :3] -= spring * sb[:, :, None] * sa[:, None, :]
        n = len(self.scale)
        for ends, s in ((a, sa), (b, sb)):
            total = sum_per_element(ends, spring * s[:, :, None] * s[:, None, :], n)
            touched = np.unique(ends)
            matrix.data[self.at_diag[touched], :3, :3] += total[touched]

    def load(self) -> np.ndarray:
        """(6N,) the active springs' loads at zero displacement, scaled like the system's."""
        n = len(self.scale)
        force = np.zeros((n, 6))
        on = np.flatnonzero(self.pair_on)
        push = (-self.k_contact * self.gap0[on])[:, None] * self.axis[on]  # on b; a gap pulls together
        force[:, :3] = sum_per_element(np.concatenate([self.pairs[on, 1], self.pairs[on, 0]]),
                                       np.concatenate([push, -push]), n)
        e = self.floor_elem[self.floor_on]
        force[e, 1] -= self.k_floor * self.floor_gap0[self.floor_on]
        return (force * self.scale).ravel()
