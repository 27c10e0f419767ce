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


def pack_box(count: int, radius: float, centre_lo, centre_hi, seed: int, max_iterations: int = 2000,
             tolerance: float = 1e-9) -> PackingResult:
    """Pack `count` spheres of `radius` with centres in the box [centre_lo, centre_hi], no overlap.

    The paper keeps the *centres* inside the object (a sphere may stick out of a face by up to r;
    the element is drawn as its Voronoi cell clipped to the object, so nothing shows). Requiring
    whole spheres inside would not even fit the paper's 2048 elements of r = 0.017 m into its
    0.08 m deep wall.

    Each sweep moves every overlapping pair apart along its centre line by half the overlap each
    (plus a tiny over-relaxation so the sweep converges rather than creeping), then clamps centres
    into the box. If the box is too full to converge, the most-overlapped elements are removed
    and the count actually achieved is reported.
    """
    lo = np.asarray(centre_lo, dtype=np.float64)
    hi = np.asarray(centre_hi, dtype=np.float64)
    if np.any(hi < lo):
        raise ValueError(f"empty packing box {centre_lo}..{centre_hi}")
    rng = np.random.default_rng(seed)
    pos = lo + rng.random((count, 3)) * (hi - lo)
    diameter = 2.0 * radius
    target = diameter * (1.0 - tolerance)
    iteration = 0
    for iteration in range(1, max_iterations + 1):
        pairs = cKDTree(pos).query_pairs(target, output_type="ndarray")
        if len(pairs) == 0:
            break
        d = pos[pairs[:, 1]] - pos[pairs[:, 0]]
        dist = np.linalg.norm(d, axis=1)
        # coincident centres get a seeded random direction instead of a division by zero
        tiny = dist < 1e-12 * diameter
        if np.any(tiny):
            d[tiny] = rng.normal(size=(int(tiny.sum()), 3))
            dist[tiny] = np.linalg.norm(d[tiny], axis=1)
        push = (0.5 * 1.05 * (diameter - dist) / dist)[:, None] * d
        delta = np.zeros_like(pos)
        np.add.at(delta, pairs[:, 1], push)
        np.add.at(delta, pairs[:, 0], -push)
        pos = np.clip(pos + delta, lo, hi)
    removed = 0
    pairs = cKDTree(pos).query_pairs(target, output_type="ndarray")
    while len(pairs):  # did not converge: drop the element in most overlaps, repeat
        worst = np.bincount(pairs.ravel(), minlength=len(pos)).argmax()
        pos = np.delete(pos, worst, axis=0)
        removed += 1
        pairs = cKDTree(pos).query_pairs(target, output_type="ndarray")
    return PackingResult(pos, count, min_centre_distance(pos), iteration, removed)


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
