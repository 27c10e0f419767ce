"""K's assembly (sim/build/stiffness.py) as one Taichi kernel on every CPU core, where Taichi runs
on a CPU: each element writes its own row of blocks, in column order, straight into the matrix.

The numpy assembly forms every bond's block in a temporary (1.8 GB at 10^6 elements), scatters the
blocks to their rows (3.9 GB touched in random order: a page fault per block) and sums the diagonal
blocks by 21 bincounts; at 10^6 elements it took 27 s here. A row at a time, each row's blocks are
one contiguous stretch of the matrix, written once.

A row is element i's bonds in the order of the bond adjacency (sim/build/bonds.bond_adjacency),
which is by bond index: for Delaunay bonds (first end < second, sorted) that is by the other end,
so the row is its lower neighbours, then i itself, then its upper neighbours. `row_pattern` checks
that and returns None otherwise (the caller then assembles with numpy).
"""

import numpy as np
import taichi as ti

B = 6  # a block's size: each element's translation and rotation

int_array = ti.types.ndarray(dtype=ti.i32, ndim=1)
attach_array = ti.types.ndarray(dtype=ti.f64, ndim=3)
blocks_array = ti.types.ndarray(dtype=ti.f64, ndim=3)
vector_array = ti.types.ndarray(dtype=ti.f64, ndim=2)


@ti.func
def _skew(r):
    return ti.Matrix([[0.0, -r[2], r[1]], [r[2], 0.0, -r[0]], [-r[1], r[0], 0.0]], dt=ti.f64)


@ti.func
def _vec(attach: ti.template(), bond, end):
    return ti.Vector([attach[bond, end, 0], attach[bond, end, 1], attach[bond, end, 2]], dt=ti.f64)


@ti.kernel
def _assemble(offset: int_array, bond: int_array, side: int_array, lower: int_array, anchored: int_array,
              attach: attach_array, kb: ti.f64, kt: ti.f64, blocks: blocks_array):
    for i in range(anchored.shape[0]):
        first, base = offset[i], offset[i] + i  # row i starts after i diagonal blocks and offset[i] others
        count, arm_sum = ti.f64(0.0), ti.Vector([0.0, 0.0, 0.0], dt=ti.f64)
        rr, twist = ti.Matrix.zero(ti.f64, 3, 3), ti.Matrix.zero(ti.f64, 3, 3)
        for k in range(offset[i + 1] - first):
            b, s = bond[first + k], side[first + k]
            r_a, r_b = _vec(attach, b, 0), _vec(attach, b, 1)
            axis = r_a / r_a.norm()
            nn = axis.outer_product(axis)
            s_a, s_b = _skew(r_a), _skew(r_b)
            # K_ab = kb [[-I, S_b], [-S_a, S_a S_b]] - kt [[0, 0], [0, n n^T]], written as it is in
            # the first end's row and transposed in the second's: K stays symmetric to the bit
            ss = kb * (s_a @ s_b) - kt * nn
            e = base + k + (1 if k >= lower[i] else 0)
            for c in ti.static(range(3)):
                for d in ti.static(range(3)):
                    if s == 0:
                        blocks[e, c, d] = -kb if c == d else 0.0
                        blocks[e, c, 3 + d] = kb * s_b[c, d]
                        blocks[e, 3 + c, d] = -kb * s_a[c, d]
                        blocks[e, 3 + c, 3 + d] = ss[c, d]
                    else:
                        blocks[e, c, d] = -kb if c == d else 0.0
                        blocks[e, c, 3 + d] = -kb * s_a[d, c]
                        blocks[e, 3 + c, d] = kb * s_b[d, c]
                        blocks[e, 3 + c, 3 + d] = ss[d, c]
            own = r_a if s == 0 else r_b
            count += 1.0
            arm_sum += own
            rr += own.outer_product(own)
            twist += nn
        # K_ii = kb [[count I, -S(sum r)], [S(sum r), -(sum r r^T - |r|^2 I)]] + kt [[0, 0], [0, sum n n^T]]
        s_sum = _skew(arm_sum)
        r2 = rr[0, 0] + rr[1, 1] + rr[2, 2]
        e = base + lower[i]
        for c in ti.static(range(3)):
            for d in ti.static(range(3)):
                blocks[e, c, d] = kb * (count + anchored[i]) if c == d else 0.0
                blocks[e, c, 3 + d] = -kb * s_sum[c, d]
                blocks[e, 3 + c, d] = kb * s_sum[c, d]
                blocks[e, 3 + c, 3 + d] = -kb * (rr[c, d] - (r2 if c == d else 0.0)) + kt * twist[c, d]


def row_pattern(model):
    """(indptr, indices, lower) of K's block rows from the bond adjacency, or None where a row's
    bonds are not in column order or the counts pass int32: lower[i] is how many of element i's
    neighbours come before it."""
    offset, bond, side = model.adjacency
    n, m = model.n_elements, model.n_bonds
    if n + 2 * m >= 2 ** 31:
        return None
    other = model.bond_pairs[bond, 1 - side]
    row = np.repeat(np.arange(n), np.diff(offset))
    if np.any((np.diff(other) <= 0) & (row[1:] == row[:-1])) or np.any(other == row):
        return None
    lower = np.bincount(row[other < row], minlength=n)
    indptr = (offset + np.arange(n + 1)).astype(np.int64)
    indices = np.empty(n + 2 * m, dtype=np.int64)
    is_diagonal = np.zeros(n + 2 * m, dtype=bool)
    is_diagonal[indptr[:-1] + lower] = True
    indices[is_diagonal] = np.arange(n)
    indices[~is_diagonal] = other
    return indptr, indices, lower.astype(np.int32)


def assemble(model, kb: float, kt: float, pattern):
    """K's blocks ((N + 2M, 6, 6) float64, rows in `pattern`'s order: `row_pattern`)."""
    offset, bond, side = model.adjacency
    n = model.n_elements
    anchored = np.zeros(n, dtype=np.int32)
    anchored[np.asarray(model.anchor_elem, dtype=np.int64)] = 1
    blocks = np.empty((len(pattern[1]), B, B))
    _assemble(offset.astype(np.int32), bond.astype(np.int32, copy=False), side.astype(np.int32, copy=False),
              pattern[2], anchored, np.ascontiguousarray(model.bond_attach, dtype=np.float64), float(kb), float(kt), blocks)
    return blocks


@ti.kernel
def _product(indptr: int_array, indices: int_array, data: blocks_array, x: vector_array, y: vector_array):
    for i in range(y.shape[0]):
        acc = ti.Vector([0.0] * B, dt=ti.f64)
        for e in range(indptr[i], indptr[i + 1]):
            j = indices[e]
            for c in ti.static(range(B)):
                for d in ti.static(range(B)):
                    acc[c] += data[e, c, d] * x[j, d]
        for c in ti.static(range(B)):
            y[i, c] = acc[c]


class BlockProduct:
    """y = K x on every core for a 6 x 6 block-sparse `matrix` (scipy BSR, float64), read in place."""

    def __init__(self, matrix):
        if matrix.blocksize != (B, B) or matrix.data.dtype != np.float64 or not matrix.data.flags.c_contiguous \
                or len(matrix.indices) >= 2 ** 31:
            raise ValueError("a block product takes a contiguous float64 BSR matrix of 6 x 6 blocks, fewer than 2^31 of them")
        self.n = matrix.shape[0] // B
        self.indptr = matrix.indptr.astype(np.int32)
        self.indices = matrix.indices.astype(np.int32)
        self.data = matrix.data  # (blocks, 6, 6), the matrix's own array

    def __call__(self, x):
        """K x (flat float64 vectors)."""
        x = np.ascontiguousarray(x, dtype=np.float64).reshape(self.n, B)
        y = np.empty_like(x)
        _product(self.indptr, self.indices, self.data, x, y)
        return y.reshape(-1)
