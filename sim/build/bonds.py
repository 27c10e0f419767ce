"""Gap springs (bonds) from the 3-D Delaunay tetrahedralisation of the element centres (paper 3.1).

Rule for dropping edges, documented in docs/scenes.md: a Delaunay edge longer than
`max_length_factor x 2r` is dropped. In a packing whose nearest centres are 2r apart, such an edge
spans a gap wide enough for another element; in the thin wall these are almost all hull slivers
lying along a face, which would otherwise tie far-apart surface elements together. Degenerate
(coplanar) input has no tetrahedra and gives no Delaunay bonds.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import Delaunay, QhullError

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
    """Delaunay edges no longer than max_length_factor x 2r, shape (M, 2), i < j, sorted."""
    edges = delaunay_edges(centres)
    length = np.linalg.norm(centres[edges[:, 1]] - centres[edges[:, 0]], axis=1)
    return edges[length <= max_length_factor * 2.0 * radius]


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
