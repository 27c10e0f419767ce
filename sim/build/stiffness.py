"""The bonded network's stiffness matrix K (6 dof per element: translation u, small rotation theta),
linearised at the packing, as a block-sparse matrix of 6 x 6 blocks.

Per bond (ends a, b, attachment vectors r_a, r_b from each centre to the midpoint, unit axis n):
- gap spring (eq. 7): e = u_b - u_a + theta_b x r_b - theta_a x r_a, energy k |e|^2 / 2;
- twist spring: t = (theta_b - theta_a) . n, energy k_t t^2 / 2;
plus anchors, energy k |u|^2 / 2. With S(r) the cross-product matrix (theta x r = -S(r) theta) the
blocks are, written out so no (bonds, 12, 12) array is ever formed (7 GB at 10^6 elements):

    K_aa = k [[I, -S_a], [S_a, -S_a S_a]] + k_t [[0, 0], [0, n n^T]]   (and K_bb with r_b)
    K_ab = k [[-I, S_b], [-S_a, S_a S_b]] - k_t [[0, 0], [0, n n^T]],  K_ba = K_ab^T

Diagonal blocks are sums over an element's bonds of terms linear or quadratic in r, gathered by
bincount. The static equilibrium (sim/step/equilibrium.py) solves with K; the stability bound
(sim/build/stability.py) takes its largest mass-weighted eigenvalue.
"""
from __future__ import annotations

import numpy as np
from scipy.sparse import bsr_matrix


def skew(r):
    """(M, 3, 3) cross-product matrices: skew(r) @ v = r x v."""
    z = np.zeros(len(r))
    return np.stack([np.stack([z, -r[:, 2], r[:, 1]], -1), np.stack([r[:, 2], z, -r[:, 0]], -1),
                     np.stack([-r[:, 1], r[:, 0], z], -1)], 1)


def sum_per_element(index, values, n: int) -> np.ndarray:
    """(N, ...) the sums of values (M, ...) over the rows whose index (M,) is each element's."""
    flat = values.reshape(len(values), int(np.prod(values.shape[1:])))  # -1 fails on no rows
    return np.stack([np.bincount(index, flat[:, k], minlength=n) for k in range(flat.shape[1])], axis=1) \
        .reshape((n,) + values.shape[1:])


def _diagonal_blocks(model, kb, kt, axis):
    """(N, 6, 6): each element's own block, summed over its bond ends and its anchor."""
    n, pairs, att = model.n_elements, model.bond_pairs, model.bond_attach
    ends = pairs.T.reshape(-1)                       # first ends, then second ends
    arm = np.concatenate([att[:, 0], att[:, 1]])     # each end's attachment vector
    nn = np.concatenate([axis, axis])

    def total(values):  # (2M, ...) -> (N, ...) summed per element
        return sum_per_element(ends, values, n)

    count = np.bincount(ends, minlength=n).astype(np.float64)
    s_sum = skew(total(arm))                                              # sum of S(r)
    # S(r) S(r) = r r^T - |r|^2 I
    rr = total(np.einsum("mi,mj->mij", arm, arm))
    r2 = np.einsum("nii->n", rr)
    ss_sum = rr - r2[:, None, None] * np.eye(3)
    twist = total(np.einsum("mi,mj->mij", nn, nn))
    block = np.zeros((n, 6, 6))
    block[:, :3, :3] = kb * count[:, None, None] * np.eye(3)
    block[:, :3, 3:] = -kb * s_sum
    block[:, 3:, :3] = kb * s_sum
    block[:, 3:, 3:] = -kb * ss_sum + kt * twist
    anchored = np.asarray(model.anchor_elem)
    block[anchored, :3, :3] += kb * np.eye(3)
    return block


def bonded_stiffness(model, on_cpu_kernel: bool | None = None) -> bsr_matrix:
    """K (6N x 6N, symmetric, 6 x 6 blocks; rows of element i: u_i then theta_i), N m / rad units.
    Assembled by a Taichi kernel where Taichi runs on a CPU and the wall is big enough
    (`sim.runtime.cpu_kernels_for`; sim/build/stiffness_kernels.py), else by numpy;
    `on_cpu_kernel` True or False says which."""
    mat = model.scene.material
    kb, kt = mat.bond_stiffness_n_m, mat.bond_twist_stiffness_n_m_rad
    n, pairs, att = model.n_elements, model.bond_pairs, model.bond_attach
    if on_cpu_kernel is None:
        from sim.runtime import cpu_kernels_for
        on_cpu_kernel = cpu_kernels_for(n)
    if on_cpu_kernel:
        from sim.build import stiffness_kernels
        pattern = stiffness_kernels.row_pattern(model)
        if pattern is not None:
            blocks = stiffness_kernels.assemble(model, kb, kt, pattern)
            return bsr_matrix((blocks, pattern[1], pattern[0]), shape=(6 * n, 6 * n))
    m = len(pairs)
    axis = att[:, 0] / np.linalg.norm(att[:, 0], axis=1, keepdims=True) if m else np.zeros((0, 3))
    s_a, s_b = skew(att[:, 0]), skew(att[:, 1])
    off = np.zeros((m, 6, 6))
    off[:, :3, :3] = -kb * np.eye(3)
    off[:, :3, 3:] = kb * s_b
    off[:, 3:, :3] = -kb * s_a
    off[:, 3:, 3:] = kb * (s_a @ s_b) - kt * np.einsum("mi,mj->mij", axis, axis)
    del s_a, s_b
    # rows: each element's diagonal block, then one block per bond end (K_ab in row a, K_ba in b)
    row = np.concatenate([np.arange(n), pairs[:, 0], pairs[:, 1]])
    col = np.concatenate([np.arange(n), pairs[:, 1], pairs[:, 0]])
    # each block goes straight to its place in row-major order: concatenating the blocks and then
    # reordering them was two passes over 4 GB at 10^6 elements, with both copies held at once
    place = np.empty(len(row), dtype=np.int64)
    place[np.lexsort((col, row))] = np.arange(len(row))
    blocks = np.empty((len(row), 6, 6))
    blocks[place[:n]] = _diagonal_blocks(model, kb, kt, axis)
    blocks[place[n:n + m]] = off
    blocks[place[n + m:]] = off.transpose(0, 2, 1)
    del off
    indices = np.empty_like(col)
    indices[place] = col
    indptr = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.bincount(row, minlength=n), out=indptr[1:])
    return bsr_matrix((blocks, indices, indptr), shape=(6 * n, 6 * n))
