"""The stratified packing's sweeps (sim/build/packing.py) as a Taichi kernel on every CPU core,
where Taichi runs on a CPU.

numpy's sweep gathers both ends of every candidate pair, measures them, scatters the pushes by six
bincounts and writes the moved elements back: ~250 sweeps over ~7 candidate pairs per element,
most of a 10^6 wall's 40-50 s of packing. Here each element sums the pushes of its own overlapping
candidates (a candidate list per element, both directions of each pair) from the sweep's old
positions into new ones: a Jacobi sweep like numpy's, so the result does not depend on the
threads, only summed in another order (its bits differ from numpy's).
"""

import numpy as np
import taichi as ti

index_array = ti.types.ndarray(dtype=ti.i32, ndim=1)
points_array = ti.types.ndarray(dtype=ti.f64, ndim=2)
stats_array = ti.types.ndarray(dtype=ti.f64, ndim=1)


@ti.kernel
def _sweep(pos: points_array, out: points_array, reference: points_array, offset: index_array,
           neighbour: index_array, lo: points_array, hi: points_array, diameter: ti.f64, target2: ti.f64,
           factor: ti.f64, tiny: ti.f64, stats: stats_array):
    """out = pos pushed apart and clamped into the box; stats: [overlapping pair ends, coincident
    ends, the largest squared drift of out from `reference`]."""
    for i in range(pos.shape[0]):
        p = ti.Vector([pos[i, 0], pos[i, 1], pos[i, 2]], dt=ti.f64)
        delta = ti.Vector([0.0, 0.0, 0.0], dt=ti.f64)
        for k in range(offset[i], offset[i + 1]):
            j = neighbour[k]
            d = ti.Vector([pos[j, 0], pos[j, 1], pos[j, 2]], dt=ti.f64) - p
            dist2 = d.dot(d)
            if dist2 < target2:
                dist = ti.sqrt(dist2)
                stats[0] += 1.0
                if dist < tiny:
                    stats[1] += 1.0
                else:
                    delta -= (0.5 * factor * (diameter - dist) / dist) * d
        drift = ti.f64(0.0)
        for c in ti.static(range(3)):
            x = ti.min(ti.max(p[c] + delta[c], lo[0, c]), hi[0, c])
            out[i, c] = x
            drift += (x - reference[i, c]) ** 2
        ti.atomic_max(stats[2], drift)


@ti.func
def _cell_of(pos: ti.template(), i, origin: ti.template(), cell: ti.f64, grid: ti.template()):
    c = ti.Vector([0, 0, 0])
    for a in ti.static(range(3)):
        c[a] = ti.min(ti.max(ti.cast(ti.floor((pos[i, a] - origin[0, a]) / cell), ti.i32), 0), grid[a] - 1)
    return c


@ti.kernel
def _neighbours(pos: points_array, origin: points_array, cell: ti.f64, grid: index_array, start: index_array,
                by_cell: index_array, cell_pos: points_array, cutoff2: ti.f64, offset: index_array,
                neighbour: index_array, fill: ti.i32):
    """Each element's candidates, the elements within the cutoff in its own and the 26 cells around
    it, in a fixed order (cells in turn, elements of a cell by index): counts into offset[i + 1]
    (fill 0), or the lists into neighbour from offset[i] (fill 1). `cell_pos`: the positions in
    cell order, so a cell's elements are read in one stretch (10^6 elements: 2x faster)."""
    for i in range(pos.shape[0]):
        c = _cell_of(pos, i, origin, cell, grid)
        p = ti.Vector([pos[i, 0], pos[i, 1], pos[i, 2]], dt=ti.f64)
        found = offset[i] if fill else 0
        for dx, dy, dz in ti.static(ti.ndrange((-1, 2), (-1, 2), (-1, 2))):
            x, y, z = c[0] + dx, c[1] + dy, c[2] + dz
            if 0 <= x < grid[0] and 0 <= y < grid[1] and 0 <= z < grid[2]:
                key = (x * grid[1] + y) * grid[2] + z
                for s in range(start[key], start[key + 1]):
                    j = by_cell[s]
                    d = ti.Vector([cell_pos[s, 0], cell_pos[s, 1], cell_pos[s, 2]], dt=ti.f64) - p
                    if j != i and d.dot(d) <= cutoff2:
                        if fill:
                            neighbour[found] = j
                        found += 1
        if not fill:
            offset[i + 1] = found


class Sweeps:
    """The sweeps on one candidate list: every pair of elements of `pos` within `cutoff` (m), found
    on a grid of cells of that size (a k-d tree's pairs and their sort into lists took 1.1 + 0.5 s
    per list at 10^6 elements, 9 lists in a packing)."""

    def __init__(self, pos: np.ndarray, cutoff: float, lo, hi):
        count = len(pos)
        self.lo, self.hi = (np.asarray(v, dtype=np.float64).reshape(1, 3) for v in (lo, hi))
        grid = (np.floor((self.hi[0] - self.lo[0]) / cutoff).astype(np.int64) + 1).astype(np.int32)
        if np.prod(grid.astype(np.int64)) >= 2 ** 31 - 1 or count >= 2 ** 31:
            raise ValueError("a packing grid of more than 2^31 cells")
        cells = np.floor((pos - self.lo) / cutoff).astype(np.int64)
        cells = np.minimum(np.maximum(cells, 0), grid - 1)
        key = (cells[:, 0] * grid[1] + cells[:, 1]) * grid[2] + cells[:, 2]
        by_cell = np.argsort(key, kind="stable").astype(np.int32)
        start = np.zeros(int(np.prod(grid.astype(np.int64))) + 1, dtype=np.int32)
        np.cumsum(np.bincount(key, minlength=len(start) - 1), out=start[1:])
        self.offset = np.zeros(count + 1, dtype=np.int32)
        args = (pos, self.lo, float(cutoff), grid, start, by_cell, pos[by_cell], float(cutoff) ** 2, self.offset)
        _neighbours(*args, np.zeros(1, dtype=np.int32), 0)
        np.cumsum(self.offset, out=self.offset)
        self.neighbour = np.empty(int(self.offset[-1]), dtype=np.int32)
        _neighbours(*args, self.neighbour, 1)
        self.stats = np.zeros(3)

    def pairs(self) -> np.ndarray:
        """(P, 2) the candidate pairs, first end < second."""
        row = np.repeat(np.arange(len(self.offset) - 1), np.diff(self.offset))
        keep = row < self.neighbour
        return np.stack([row[keep], self.neighbour[keep]], axis=1)

    def sweep(self, pos, out, reference, diameter: float, target2: float, factor: float, tiny: float):
        """One sweep from `pos` into `out`: (overlapping pair ends, coincident ends, largest squared
        drift from `reference`)."""
        self.stats[:] = 0.0
        _sweep(pos, out, reference, self.offset, self.neighbour, self.lo, self.hi, diameter, target2, factor, tiny,
               self.stats)
        return int(self.stats[0]), int(self.stats[1]), float(self.stats[2])
