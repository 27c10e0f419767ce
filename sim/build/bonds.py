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

TILE_ELEMENTS = 4096    # walls above this are tetrahedralised in tiles of about this many (the paper's wall: one piece)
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
    corners = [(a, b) for a in range(4) for b in range(a + 1, 4)]
    edges = np.concatenate([simplices[:, [a, b]] for a, b in corners])
    return np.unique(np.sort(edges, axis=1), axis=0).astype(np.int64)


def delaunay_bonds(centres: np.ndarray, radius: float, max_length_factor: float) -> np.ndarray:
    """Delaunay edges no longer than max_length_factor x 2r, shape (M, 2), i < j, sorted.
    Walls of more than TILE_ELEMENTS elements are tetrahedralised in tiles (`tiled_delaunay_edges`)."""
    max_length = max_length_factor * 2.0 * radius
    if len(centres) > TILE_ELEMENTS:
        edges = tiled_delaunay_edges(centres, halo=max(TILE_HALO_RADII * radius, max_length))
    else:
        edges = delaunay_edges(centres)
    length = np.linalg.norm(centres[edges[:, 1]] - centres[edges[:, 0]], axis=1)
    return edges[length <= max_length]


def tiled_delaunay_edges(centres: np.ndarray, halo: float, tile_elements: int = TILE_ELEMENTS) -> np.ndarray:
    """The Delaunay edges of a big point set, tile by tile: qhull's time grows as n^1.8 on a thin
    wall (10^5 elements: 112 s in one piece), so the wall's two long axes are cut into tiles of about
    `tile_elements`, each tetrahedralised with the points within `halo` around it, and each tile
    keeps the edges whose midpoint it owns.

    Exact for every edge whose empty spheres lie within the halo: an edge of the whole set's
    tetrahedralisation is an edge of any subset's holding both ends (an empty sphere stays empty),
    and a subset's extra edges need a sphere reaching past the halo, which a dense packing's short
    edges never have (a 2 x 10^4 wall: the same 122,410 bonds as in one piece). Tiles run on every
    core (1.3x faster on 2 cores at 2 x 10^4 elements: the numpy parts hold the GIL); the result does
    not depend on their order. Returns (E, 2), i < j, sorted."""
    pts = np.asarray(centres, dtype=np.float64)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    axes = np.argsort(hi - lo)[::-1][:2]  # the wall's width and height, not its thin depth
    extent = np.maximum((hi - lo)[axes], 1e-12)
    tiles_wanted = max(1.0, len(pts) / tile_elements)
    aspect = extent[0] / extent[1]
    counts = np.maximum(1, np.round([np.sqrt(tiles_wanted * aspect), np.sqrt(tiles_wanted / aspect)])).astype(np.int64)
    size = extent / counts
    owner = np.minimum(((pts[:, axes] - lo[axes]) / size).astype(np.int64), counts - 1)  # (N, 2)

    def tile(ix, iy):
        core_lo = lo[axes] + size * (ix, iy)
        near = np.all((pts[:, axes] >= core_lo - halo) & (pts[:, axes] <= core_lo + size + halo), axis=1)
        index = np.flatnonzero(near)
        if len(index) < 5:
            return np.zeros((0, 2), dtype=np.int64)
        edges = index[delaunay_edges(pts[index])]
        mid = 0.5 * (pts[edges[:, 0]][:, axes] + pts[edges[:, 1]][:, axes])
        mine = np.all(np.minimum(((mid - lo[axes]) / size).astype(np.int64), counts - 1) == (ix, iy), axis=1)
        return edges[mine]

    from concurrent.futures import ThreadPoolExecutor
    jobs = [(ix, iy) for ix in range(counts[0]) for iy in range(counts[1]) if np.any(np.all(owner == (ix, iy), axis=1))]
    with ThreadPoolExecutor(max_workers=os.cpu_count() or 1) as pool:
        parts = list(pool.map(lambda job: tile(*job), jobs))
    edges = np.concatenate(parts) if parts else np.zeros((0, 2), dtype=np.int64)
    return np.unique(np.sort(edges, axis=1), axis=0).astype(np.int64)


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
