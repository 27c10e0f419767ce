"""Gap springs (bonds) from the 3-D Delaunay tetrahedralisation of the element centres (paper 3.1).

Rule for dropping edges, documented in docs/scenes.md: a Delaunay edge longer than
`max_length_factor x 2r` is dropped. In a packing whose nearest centres are 2r apart, such an edge
spans a gap wide enough for another element; in the thin wall these are almost all hull slivers
lying along a face, which would otherwise tie far-apart surface elements together. Degenerate
(coplanar) input has no tetrahedra and gives no Delaunay bonds.
"""
from __future__ import annotations

import os

import numpy as np
from scipy.spatial import Delaunay, QhullError

TILE_ELEMENTS = 4096    # walls above this are tetrahedralised in tiles (the paper's wall: one piece)
TILE_TARGET = 2048      # elements per tile: 10^5 elements in 2.8 s against 4.5 s with tiles of 4096
                        # (the same 622,174 bonds as in one piece, which takes 177 s)
TILE_HALO_RADII = 8.0   # each tile also takes the centres within this x r of it (at least a bond's length)

CRITERIA = ("stretch", "bend", "twist")  # what broke a bond: bond_broken_by codes 1, 2, 3 (0: intact)


def delaunay_edges(centres: np.ndarray) -> np.ndarray:
    """Unique undirected edges (i < j) of the Delaunay tetrahedralisation, sorted, shape (E, 2)."""
    if len(centres) < 4:
        return np.zeros((0, 2), dtype=np.int64)
    try:
        simplices = Delaunay(centres).simplices
    except QhullError:
        return np.zeros((0, 2), dtype=np.int64)
    return _unique_edges(np.sort(simplices, axis=1), len(centres))


def _unique_edges(corners: np.ndarray, n: int) -> np.ndarray:
    """The sorted unique (i < j) edges of tetrahedra whose corners are sorted along each row."""
    c = corners.astype(np.int64)
    corner_pairs = [(a, b) for a in range(4) for b in range(a + 1, 4)]
    return _unique_pairs(np.concatenate([c[:, a] for a, _ in corner_pairs]),
                         np.concatenate([c[:, b] for _, b in corner_pairs]), n)


def _unique_pairs(first: np.ndarray, second: np.ndarray, n: int) -> np.ndarray:
    """The sorted unique pairs (first[k], second[k]) of indices below n, shape (E, 2): each pair as
    one key i n + j (a 1-D sort: ~10x faster than a unique over rows)."""
    keys = np.unique(first.astype(np.int64) * n + second)
    return np.stack([keys // n, keys % n], axis=1)


def delaunay_bonds(centres: np.ndarray, radius: float, max_length_factor: float) -> np.ndarray:
    """Delaunay edges no longer than max_length_factor x 2r, shape (M, 2), i < j, sorted.
    Walls of more than TILE_ELEMENTS elements are tetrahedralised in tiles (`tiled_delaunay_edges`)."""
    max_length = max_length_factor * 2.0 * radius
    if len(centres) > TILE_ELEMENTS:
        edges = tiled_delaunay_edges(centres, halo=max(TILE_HALO_RADII * radius, max_length), tile_elements=TILE_TARGET)
    else:
        edges = delaunay_edges(centres)
    length = np.linalg.norm(centres[edges[:, 1]] - centres[edges[:, 0]], axis=1)
    return edges[length <= max_length]


def tiled_delaunay_edges(centres: np.ndarray, halo: float, tile_elements: int = TILE_TARGET) -> np.ndarray:
    """The Delaunay edges of a big point set, tile by tile: qhull's time per point grows with the
    count (a wall's 1000 points: 22 us each, 4000: 38, 16,000: 130), so the wall's two long axes are
    cut into tiles of about `tile_elements`, each tetrahedralised with the points within `halo`
    around it, and each tile keeps the edges whose midpoint it owns.

    Exact for every edge whose empty spheres lie within the halo: an edge of the whole set's
    tetrahedralisation is an edge of any subset's holding both ends (an empty sphere stays empty),
    and a subset's extra edges need a sphere reaching past the halo, which a dense packing's short
    edges never have (tests/test_big_walls.py compares with one piece). Each tile's points come from
    its own and its neighbours' buckets (no pass over the whole wall per tile). Tiles run on every
    core (qhull releases the GIL); the result does not depend on their order. Returns (E, 2),
    i < j, sorted."""
    pts = np.asarray(centres, dtype=np.float64)
    n = len(pts)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    axes = np.argsort(hi - lo)[::-1][:2]  # the wall's width and height, not its thin depth
    extent = np.maximum((hi - lo)[axes], 1e-12)
    tiles_wanted = max(1.0, n / tile_elements)
    aspect = extent[0] / extent[1]
    counts = np.maximum(1, np.round([np.sqrt(tiles_wanted * aspect), np.sqrt(tiles_wanted / aspect)])).astype(np.int64)
    size = extent / counts
    plane = pts[:, axes]
    owner = np.minimum(((plane - lo[axes]) / size).astype(np.int64), counts - 1)  # (N, 2)
    bucket = owner[:, 0] * counts[1] + owner[:, 1]
    order = np.argsort(bucket, kind="stable")
    starts = np.searchsorted(bucket[order], np.arange(counts[0] * counts[1] + 1))
    reach = np.ceil(halo / size).astype(np.int64)  # neighbouring tiles a halo can reach into

    def tile(ix, iy):
        core_lo = lo[axes] + size * (ix, iy)
        index = np.concatenate([order[starts[jx * counts[1] + jy]:starts[jx * counts[1] + jy + 1]]
                                for jx in range(max(0, ix - reach[0]), min(counts[0], ix + reach[0] + 1))
                                for jy in range(max(0, iy - reach[1]), min(counts[1], iy + reach[1] + 1))])
        index = np.sort(index[np.all((plane[index] >= core_lo - halo) & (plane[index] <= core_lo + size + halo), axis=1)])
        if len(index) < 5:
            return np.zeros((0, 2), dtype=np.int64)
        edges = index[delaunay_edges(pts[index])]
        mid = 0.5 * (plane[edges[:, 0]] + plane[edges[:, 1]])
        mine = np.all(np.minimum(((mid - lo[axes]) / size).astype(np.int64), counts - 1) == (ix, iy), axis=1)
        return edges[mine]

    from concurrent.futures import ThreadPoolExecutor
    jobs = [(ix, iy) for ix in range(counts[0]) for iy in range(counts[1])
            if starts[ix * counts[1] + iy + 1] > starts[ix * counts[1] + iy]]
    with ThreadPoolExecutor(max_workers=os.cpu_count() or 1) as pool:
        parts = list(pool.map(lambda job: tile(*job), jobs))
    if not parts:
        return np.zeros((0, 2), dtype=np.int64)
    edges = np.concatenate(parts)
    return _unique_pairs(edges[:, 0], edges[:, 1], n)  # index is sorted: each edge is already i < j


def bond_adjacency(pairs: np.ndarray, n_elements: int):
    """CSR lists of the bonds touching each element, so forces are gathered without atomics.

    Returns (offset (N+1,), bond index (2M,), side (2M,)): side 0 means the element is the bond's
    first end, 1 its second.
    """
    ends = pairs.reshape(-1)
    bond = np.repeat(np.arange(len(pairs)), 2)
    side = np.tile([0, 1], len(pairs))
    order = np.argsort(ends, kind="stable")
    offset = np.zeros(n_elements + 1, dtype=np.int64)
    np.cumsum(np.bincount(ends, minlength=n_elements), out=offset[1:])
    return offset, bond[order].astype(np.int32), side[order].astype(np.int32)
