"""The static solve's two hot operations on every CPU core: block Gauss-Seidel sweeps and the
product with K (`BlockProduct`, sim/build/stiffness_kernels.py, which the stability bound's
eigensolve shares), as Taichi kernels on the numpy arrays themselves (no copy; the kernels take
them as ndarrays, so they compile once per process, whatever the wall's size). Scaling K in place
is one more.

pyamg's block Gauss-Seidel and scipy's block-sparse product run on one core, and were most of a
CG iteration (10^5 wall: two sweeps of 40 ms and two products of 30 ms in ~280 ms).

A sweep splits the rows into `parts` contiguous ranges; elements are in spatial order
(sim/build/packing.spatial_order), so a range is one stretch of wall. The rows coupled to another
part (those along the cuts) form a separator, swept alone after the parts (forward) or before them
(backward). A part's other rows read only their own part and the separator, which nobody writes
meanwhile, so a sweep is exactly a sequential Gauss-Seidel sweep in the order (part 0, part 1, ...,
separator), whatever the threads' timing: deterministic, and forward then backward is a symmetric
smoother, as CG's preconditioner must be.
"""

import numpy as np
import taichi as ti

from sim.build.stiffness_kernels import BlockProduct

# Taichi splits a CPU range loop into blocks of at least 512 iterations, one block per thread:
# iteration p x 512 is part p's sweep (sim/step/solver.py's frame loop does the same)
PART_STRIDE = 512
# rows are split into this many parts whatever the machine's cores, so a wall's equilibrium is the
# same bit for bit on any of them (10^5 wall, 2 cores: the separator is 2043 of 10^5 rows at 4
# parts, and a forward sweep takes ~20 ms at 2 or 4 parts against 38 ms on one core)
SWEEP_PARTS = 4
B = 6  # a block's size: each element's translation and rotation

index_array = ti.types.ndarray(dtype=ti.i32, ndim=1)
blocks_array = ti.types.ndarray(dtype=ti.f64, ndim=3)
vector_array = ti.types.ndarray(dtype=ti.f64, ndim=2)


@ti.func
def _relax_row(i, indptr: ti.template(), indices: ti.template(), data: ti.template(), dinv: ti.template(),
               x: ti.template(), b: ti.template(), reverse: ti.template()):
    """x_i = D_i^-1 (b_i - sum over j != i of K_ij x_j)."""
    r = ti.Vector([b[i, c] for c in ti.static(range(B))], dt=ti.f64)
    first, count = indptr[i], indptr[i + 1] - indptr[i]
    for k in range(count):
        # a backward sweep reads the row's blocks backward too: one descending stream through K,
        # which the memory prefetcher follows (rows backward, blocks forward: 2x slower)
        e = first + k
        if ti.static(reverse):
            e = first + count - 1 - k
        j = indices[e]
        if j != i:
            for c in ti.static(range(B)):
                for d in ti.static(range(B)):
                    r[c] -= data[e, c, d] * x[j, d]
    for c in ti.static(range(B)):
        s = ti.f64(0.0)
        for d in ti.static(range(B)):
            s += dinv[i, c, d] * r[d]
        x[i, c] = s


@ti.kernel
def _forward(indptr: index_array, indices: index_array, data: blocks_array, dinv: blocks_array,
             x: vector_array, b: vector_array, rows: index_array, bounds: index_array, parts: ti.i32):
    for slot in range(parts * PART_STRIDE):
        if slot % PART_STRIDE == 0:
            p = slot // PART_STRIDE
            for k in range(bounds[p], bounds[p + 1]):
                _relax_row(rows[k], indptr, indices, data, dinv, x, b, False)
    ti.loop_config(serialize=True)
    for k in range(bounds[parts], bounds[parts + 1]):  # the separator, after every part
        _relax_row(rows[k], indptr, indices, data, dinv, x, b, False)


@ti.kernel
def _backward(indptr: index_array, indices: index_array, data: blocks_array, dinv: blocks_array,
              x: vector_array, b: vector_array, rows: index_array, bounds: index_array, parts: ti.i32):
    ti.loop_config(serialize=True)
    for k in range(bounds[parts + 1] - bounds[parts]):  # the separator first, in reverse
        _relax_row(rows[bounds[parts + 1] - 1 - k], indptr, indices, data, dinv, x, b, True)
    for slot in range(parts * PART_STRIDE):
        if slot % PART_STRIDE == 0:
            p = slot // PART_STRIDE
            for k in range(bounds[p + 1] - bounds[p]):
                _relax_row(rows[bounds[p + 1] - 1 - k], indptr, indices, data, dinv, x, b, True)


@ti.kernel
def _scale(indptr: index_array, indices: index_array, data: blocks_array, scale: vector_array):
    for i in range(scale.shape[0]):
        for e in range(indptr[i], indptr[i + 1]):
            j = indices[e]
            for c in ti.static(range(B)):
                for d in ti.static(range(B)):
                    data[e, c, d] *= scale[i, c] * scale[j, d]


def scale_blocks(matrix, scale):
    """D K D in place on a 6 x 6 block `matrix` (D = diag(scale), `scale` (N, 6)), a row per thread."""
    if matrix.blocksize != (B, B) or matrix.data.dtype != np.float64 or not matrix.data.flags.c_contiguous:
        raise ValueError("scale_blocks takes a contiguous float64 BSR matrix of 6 x 6 blocks")
    _scale(matrix.indptr.astype(np.int32), matrix.indices.astype(np.int32, copy=False), matrix.data,
           np.ascontiguousarray(scale, dtype=np.float64))


@ti.kernel
def _invert(data: blocks_array, diagonal: index_array, dinv: blocks_array):
    """dinv[i] = data[diagonal[i]]^-1 by Gauss-Jordan without pivoting: the blocks are symmetric
    positive definite (np.linalg.inv of 10^6 blocks took 2.6 s on one core)."""
    for i in range(diagonal.shape[0]):
        a = ti.Matrix.zero(ti.f64, B, B)
        inv = ti.Matrix.identity(ti.f64, B)
        for r in ti.static(range(B)):
            for c in ti.static(range(B)):
                a[r, c] = data[diagonal[i], r, c]
        for k in ti.static(range(B)):
            pivot = 1.0 / a[k, k]
            for c in ti.static(range(B)):
                a[k, c] *= pivot
                inv[k, c] *= pivot
            for r in ti.static(range(B)):
                if ti.static(r != k):
                    f = a[r, k]
                    for c in ti.static(range(B)):
                        a[r, c] -= f * a[k, c]
                        inv[r, c] -= f * inv[k, c]
        for r in ti.static(range(B)):
            for c in ti.static(range(B)):
                dinv[i, r, c] = inv[r, c]


def available(n_elements: int) -> bool:
    """Whether a wall of `n_elements` is solved on these kernels (`sim.runtime.cpu_kernels_for`:
    Taichi runs on a CPU, where they read K in place, and the wall repays their compilation)."""
    from sim.runtime import cpu_kernels_for
    return cpu_kernels_for(n_elements)


class BlockSweeps:
    """Gauss-Seidel sweeps and products with a 6 x 6 block-sparse `matrix` (scipy BSR, float64),
    read in place: changes to its data are seen, after `refresh` for the sweeps' block diagonal."""

    def __init__(self, matrix, parts: int = SWEEP_PARTS):
        self.product = BlockProduct(matrix)  # K x (flat float64 vectors)
        n, self.parts = self.product.n, max(1, int(parts))
        self.n, self.indptr, self.indices, self.data = n, self.product.indptr, self.product.indices, self.product.data
        from sim.step.equilibrium_contacts import block_positions
        self.diagonal = block_positions(matrix, np.arange(n), np.arange(n))  # each row's own block
        row = np.repeat(np.arange(n, dtype=np.int32), np.diff(self.indptr))
        cuts = np.linspace(0, n, self.parts + 1).astype(np.int64)
        part = np.searchsorted(cuts, np.arange(n), side="right") - 1
        coupled = np.zeros(n, dtype=bool)
        coupled[row[part[row] != part[self.indices]]] = True
        rows = [np.flatnonzero(~coupled[cuts[p]:cuts[p + 1]]) + cuts[p] for p in range(self.parts)]
        rows.append(np.flatnonzero(coupled))  # the separator
        self.rows = np.concatenate(rows).astype(np.int32)
        self.bounds = np.concatenate([[0], np.cumsum([len(r) for r in rows])]).astype(np.int32)
        self.separator = len(rows[-1])
        self.diagonal = self.diagonal.astype(np.int32)
        self.dinv = None  # taken at the first sweep, or by `refresh` (each multigrid hierarchy does)

    def refresh(self):
        """Take the block diagonal's inverse again (after the matrix's data changed)."""
        if self.dinv is None:
            self.dinv = np.empty((self.n, B, B))
        _invert(self.data, self.diagonal, self.dinv)

    def _vectors(self, x, b):
        if self.dinv is None:
            self.refresh()
        if not (x.flags.c_contiguous and x.dtype == np.float64):  # a reshaped copy would lose the sweep
            raise ValueError("a sweep updates x in place: it must be a contiguous float64 array")
        return x.reshape(self.n, B), np.ascontiguousarray(b, dtype=np.float64).reshape(self.n, B)

    def forward(self, x, b):
        """One forward sweep on K x = b, in place on x (flat, float64)."""
        xv, bv = self._vectors(x, b)
        _forward(self.indptr, self.indices, self.data, self.dinv, xv, bv, self.rows, self.bounds, self.parts)

    def backward(self, x, b):
        """One backward sweep (the forward one's steps in reverse order), in place on x."""
        xv, bv = self._vectors(x, b)
        _backward(self.indptr, self.indices, self.data, self.dinv, xv, bv, self.rows, self.bounds, self.parts)
