"""Random packing of equal spheres into a box (docs/method.md §2, paper 3.1).

Centres are drawn uniformly inside the box, then pushed apart by a contact-like displacement until
no two centres are closer than 2r, while staying inside the box. The layout depends only on the
box, the count, the radius and the seed: never on a brittleness map.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree


@dataclass(frozen=True)
class PackingResult:
    positions: np.ndarray     # (N, 3) centres, m
    requested: int            # elements asked for
    min_distance: float       # smallest centre distance, m (inf for one element)
    iterations: int           # relaxation sweeps used
    removed: int              # elements dropped because the box could not hold them without overlap

    @property
    def achieved(self) -> int:
        return len(self.positions)


STRATIFIED_ABOVE = 16384   # auto packing: elements beyond which the stratified packing is used
STRATIFIED_PUSH = 1.5      # stratified packing: each overlapping pair is pushed apart by this x its overlap
RELAX_PUSH = 1.05          # relaxed packing: a tiny over-relaxation so the sweep converges rather than creeping
LIST_SKIN = 0.5            # stratified packing: candidate pairs reach this x 2r beyond contact


def pack_box(count: int, radius: float, centre_lo, centre_hi, seed: int, max_iterations: int = 2000,
             tolerance: float = 1e-9, method: str = "auto", on_cores: bool | None = None) -> PackingResult:
    """Pack `count` spheres of `radius` with centres in the box [centre_lo, centre_hi], no overlap.

    The paper keeps the *centres* inside the object (a sphere may stick out of a face by up to r;
    the element is drawn as its Voronoi cell clipped to the object, so nothing shows). Requiring
    whole spheres inside would not even fit the paper's 2048 elements of r = 0.017 m into its
    0.08 m deep wall.

    Each sweep moves every overlapping pair apart along its centre line, then clamps centres into
    the box. `method`:
    - "relax": centres drawn uniformly, each pair pushed by half its overlap x 1.05, until no two
      overlap: ~600 sweeps, a jammed packing (nearly every element touches a neighbour);
    - "stratified": one uniform centre in each of `count` cells of a grid, pairs pushed by 1.5 x
      their overlap, only the pairs near an element that moved: ~150 sweeps and 10-20x faster at
      10^5 elements, a little looser (neighbours 0.7 % further apart on average, 1 % more bonds;
      BENCHMARKS.md, Big walls);
    - "auto": relax up to STRATIFIED_ABOVE elements, stratified beyond.
    The stratified sweeps run as a Taichi kernel on every core where Taichi runs on a CPU and the
    count is big enough (`on_cores` None: `sim.runtime.cpu_kernels_for`), or as `on_cores` says:
    the same sweeps, summed in another order.
    If the box is too full to converge, the most-overlapped elements are removed and the count
    actually achieved is reported.
    """
    lo = np.asarray(centre_lo, dtype=np.float64)
    hi = np.asarray(centre_hi, dtype=np.float64)
    if np.any(hi < lo):
        raise ValueError(f"empty packing box {centre_lo}..{centre_hi}")
    if method == "auto":
        method = "stratified" if count > STRATIFIED_ABOVE else "relax"
    rng = np.random.default_rng(seed)
    if method == "relax":
        pos, iteration = _relax(lo + rng.random((count, 3)) * (hi - lo), radius, lo, hi, rng, max_iterations, tolerance)
    elif method == "stratified":
        if on_cores is None:
            from sim.runtime import cpu_kernels_for
            on_cores = cpu_kernels_for(count)
        relax = _relax_listed_on_cores if on_cores else _relax_listed
        pos, iteration = relax(_stratified(count, lo, hi, rng), radius, lo, hi, rng, max_iterations, tolerance)
    else:
        raise ValueError(f"unknown packing method {method!r}")
    target = 2.0 * radius * (1.0 - tolerance)
    removed = 0
    pairs = cKDTree(pos).query_pairs(target, output_type="ndarray")
    while len(pairs):  # did not converge: drop the element in most overlaps, repeat
        worst = np.bincount(pairs.ravel(), minlength=len(pos)).argmax()
        pos = np.delete(pos, worst, axis=0)
        removed += 1
        pairs = cKDTree(pos).query_pairs(target, output_type="ndarray")
    return PackingResult(pos, count, min_centre_distance(pos), iteration, removed)


def _pushes(pos, pairs, diameter, factor, rng):
    """Displacement of every element that pushes each listed overlapping pair apart by factor/2 x
    its overlap each; coincident centres get a seeded random direction instead of a division by zero."""
    d = pos[pairs[:, 1]] - pos[pairs[:, 0]]
    dist = np.linalg.norm(d, axis=1)
    tiny = dist < 1e-12 * diameter
    if np.any(tiny):
        d[tiny] = rng.normal(size=(int(tiny.sum()), 3))
        dist[tiny] = np.linalg.norm(d[tiny], axis=1)
    return (0.5 * factor * (diameter - dist) / dist)[:, None] * d


def _summed_pushes(pairs, push, count):
    """(count, 3) each element's displacement: + the pushes of the pairs it ends, - those it starts."""
    return np.stack([np.bincount(pairs[:, 1], push[:, k], count) - np.bincount(pairs[:, 0], push[:, k], count)
                     for k in range(3)], axis=1)


def _relax(pos, radius, lo, hi, rng, max_iterations, tolerance):
    diameter = 2.0 * radius
    target = diameter * (1.0 - tolerance)
    iteration = 0
    for iteration in range(1, max_iterations + 1):
        pairs = cKDTree(pos).query_pairs(target, output_type="ndarray")
        if len(pairs) == 0:
            break
        push = _pushes(pos, pairs, diameter, RELAX_PUSH, rng)
        delta = np.zeros_like(pos)
        np.add.at(delta, pairs[:, 1], push)
        np.add.at(delta, pairs[:, 0], -push)
        pos = np.clip(pos + delta, lo, hi)
    return pos, iteration


def _stratified(count, lo, hi, rng):
    """`count` centres, each uniform in its own cell of a grid of at least `count` near-cubic
    cells (the cells taken at random): no Poisson clumps for the sweeps to undo."""
    extent = np.maximum(hi - lo, 0.0)
    cell = (np.prod(np.maximum(extent, 1e-12)) / count) ** (1.0 / 3.0)
    grid = np.maximum(1, np.floor(extent / cell)).astype(np.int64)
    while np.prod(grid) < count:
        grid[np.argmax(extent / grid)] += 1
    cells = rng.choice(int(np.prod(grid)), count, replace=False)
    index = np.stack(np.unravel_index(cells, grid), axis=1)
    pos = lo + (index + rng.random((count, 3))) * (extent / grid)
    # in spatial order: the sweeps' gathers then read neighbours close in memory (10^6 elements:
    # 42.7 s against 71.5 s in the draw's random order, the same 253 sweeps)
    return pos[spatial_order(pos, 2.0 * cell)]


def _relax_listed(pos, radius, lo, hi, rng, max_iterations, tolerance):
    """The sweeps on a list of candidate pairs (within 2r + skin), rebuilt once an element has
    moved half the skin; a sweep only measures the pairs with an end that moved in the last one
    (no other pair can have come closer)."""
    diameter = 2.0 * radius
    target2 = (diameter * (1.0 - tolerance)) ** 2
    skin = LIST_SKIN * diameter
    count, candidates, iteration = len(pos), None, 0
    moved = np.ones(count, dtype=bool)
    for iteration in range(1, max_iterations + 1):
        if candidates is None:
            reference = pos.copy()
            candidates = cKDTree(pos).query_pairs(diameter + skin, output_type="ndarray")
            moved[:] = True
        pairs = candidates[moved[candidates[:, 0]] | moved[candidates[:, 1]]]
        d = pos[pairs[:, 1]] - pos[pairs[:, 0]]
        pairs = pairs[np.einsum("ij,ij->i", d, d) < target2]
        if len(pairs) == 0:
            break
        push = _pushes(pos, pairs, diameter, STRATIFIED_PUSH, rng)
        moved = np.zeros(count, dtype=bool)
        moved[pairs.ravel()] = True
        delta = _summed_pushes(pairs, push, count)
        pos[moved] = np.clip(pos[moved] + delta[moved], lo, hi)
        drift = pos[moved] - reference[moved]
        if np.einsum("ij,ij->i", drift, drift).max() > (0.5 * skin) ** 2:
            candidates = None
    return pos, iteration


def _relax_listed_on_cores(pos, radius, lo, hi, rng, max_iterations, tolerance):
    """`_relax_listed`'s sweeps as a Taichi kernel on every core (sim/build/packing_kernels.py):
    the same pushes, list and rebuilds, each element summing its own; a sweep that meets
    coincident centres is numpy's (which gives them a seeded random direction)."""
    from sim.build.packing_kernels import Sweeps
    diameter = 2.0 * radius
    target2 = (diameter * (1.0 - tolerance)) ** 2
    skin = LIST_SKIN * diameter
    out, sweeps, iteration = np.empty_like(pos), None, 0
    for iteration in range(1, max_iterations + 1):
        if sweeps is None:
            reference = pos.copy()
            sweeps = Sweeps(pos, diameter + skin, lo, hi)
        overlaps, coincident, drift2 = sweeps.sweep(pos, out, reference, diameter, target2, STRATIFIED_PUSH,
                                                    1e-12 * diameter)
        if overlaps == 0:
            break
        if coincident:
            candidates = sweeps.pairs()
            d = pos[candidates[:, 1]] - pos[candidates[:, 0]]
            pairs = candidates[np.einsum("ij,ij->i", d, d) < target2]
            push = _pushes(pos, pairs, diameter, STRATIFIED_PUSH, rng)
            out = np.clip(pos + _summed_pushes(pairs, push, len(pos)), lo, hi)
            drift2 = float(np.einsum("ij,ij->i", out - reference, out - reference).max())
        pos, out = out, pos
        if drift2 > (0.5 * skin) ** 2:
            sweeps = None
    return pos, iteration


def min_centre_distance(pos: np.ndarray) -> float:
    if len(pos) < 2:
        return float("inf")
    d, _ = cKDTree(pos).query(pos, k=2)
    return float(d[:, 1].min())


def spatial_order(positions: np.ndarray, cell_m: float) -> np.ndarray:
    """The permutation that puts elements in Morton (Z-curve) order of their cells of size cell_m.

    Random packing leaves neighbours anywhere in memory; after this order, elements close in space
    are close in the arrays, so the bond and contact loops of a big wall read mostly cached data.
    Ties (elements of one cell) keep their packing order: the permutation is deterministic."""
    pos = np.asarray(positions, dtype=np.float64)
    if len(pos) < 2:
        return np.arange(len(pos))
    cells = np.floor((pos - pos.min(axis=0)) / cell_m).astype(np.int64)
    cells = np.minimum(cells, (1 << 21) - 1)  # 21 bits per axis fill a 63-bit code
    code = np.zeros(len(pos), dtype=np.int64)
    for bit in range(21):
        for axis in range(3):
            code |= ((cells[:, axis] >> bit) & 1) << (3 * bit + axis)
    return np.argsort(code, kind="stable")
