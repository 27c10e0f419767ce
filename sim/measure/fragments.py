"""Fragments: connected components of the elements through intact bonds (balls excluded)."""
from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components


def fragment_ids(n_elements: int, bond_pairs: np.ndarray, bond_intact: np.ndarray) -> np.ndarray:
    """Fragment id of every element, ids numbered from the largest fragment (0) down.

    Ties in size are broken by the smallest element index, so ids are deterministic.
    """
    pairs = bond_pairs[np.asarray(bond_intact, dtype=bool)]
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n_elements, n_elements))
    _, labels = connected_components(graph, directed=False)
    sizes = np.bincount(labels)
    first = np.full(len(sizes), n_elements)
    np.minimum.at(first, labels, np.arange(n_elements))
    order = np.lexsort((first, -sizes))  # largest first, then by first element
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    return rank[labels]


def fragment_table(fragment_id: np.ndarray, elem_mass: np.ndarray):
    """(element counts, masses in kg) per fragment, largest first."""
    counts = np.bincount(fragment_id)
    masses = np.bincount(fragment_id, weights=elem_mass)
    return counts, masses
