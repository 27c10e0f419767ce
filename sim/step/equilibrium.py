"""Static equilibrium of a wall under its own weight, by one sparse linear solve.

The wall is built unloaded (bonds at rest length) and would sag and sway for a long while before
settling; a dynamic settle alone leaves a residual sway that breaks the weakest bonds (p ~ 0.001).
Linearising every force about the packing gives K q = f with q = (u, theta) per element:
- gap spring (eq. 7): e = u_b - u_a + theta_b x a_b - theta_a x a_a, energy k |e|^2 / 2;
- twist spring: t = (theta_b - theta_a) . n, energy k_t t^2 / 2;
- anchors: energy k |u|^2 / 2;
- f: the elements' weights. Contacts are absent (no overlaps in the packing); the floor, which the
  anchored bottom band rests on, is left to the short dynamic settle that follows.
K is symmetric positive definite; conjugate gradients with a Jacobi preconditioner solve it.
"""
from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.linalg import LinearOperator, cg

from sim.build.blas import one_blas_thread


def _skew(a):
    """(M, 3, 3) cross-product matrices: skew(a) @ v = a x v."""
    z = np.zeros(len(a))
    return np.stack([np.stack([z, -a[:, 2], a[:, 1]], -1), np.stack([a[:, 2], z, -a[:, 0]], -1),
                     np.stack([-a[:, 1], a[:, 0], z], -1)], 1)


def static_equilibrium(model, gravity, rtol: float = 1e-10):
    """Displacements u (N, 3) and small rotation vectors theta (N, 3) of the loaded wall."""
    mat = model.scene.material
    n, pairs = model.n_elements, model.bond_pairs
    m = len(pairs)
    att = model.bond_attach
    eye = np.broadcast_to(np.eye(3), (m, 3, 3))
    # e = J q over (u_a, theta_a, u_b, theta_b): theta x a = -skew(a) theta
    jac = np.concatenate([-eye, _skew(att[:, 0]), eye, -_skew(att[:, 1])], axis=2)  # (M, 3, 12)
    k_local = mat.bond_stiffness_n_m * np.einsum("mki,mkj->mij", jac, jac)
    axis = att[:, 0] / np.linalg.norm(att[:, 0], axis=1, keepdims=True)
    g = np.concatenate([np.zeros((m, 3)), -axis, np.zeros((m, 3)), axis], axis=1)  # (M, 12)
    k_local += mat.bond_twist_stiffness_n_m_rad * np.einsum("mi,mj->mij", g, g)
    dof = np.concatenate([6 * pairs[:, :1] + np.arange(6), 6 * pairs[:, 1:] + np.arange(6)], axis=1)  # (M, 12)
    rows = np.repeat(dof, 12, axis=1).ravel()
    cols = np.tile(dof, (1, 12)).ravel()
    vals = k_local.ravel()
    anchored = 6 * np.asarray(model.anchor_elem)[:, None] + np.arange(3)
    rows = np.concatenate([rows, anchored.ravel()])
    cols = np.concatenate([cols, anchored.ravel()])
    vals = np.concatenate([vals, np.full(anchored.size, mat.bond_stiffness_n_m)])
    stiffness = coo_matrix((vals, (rows, cols)), shape=(6 * n, 6 * n)).tocsr()
    load = np.zeros((n, 6))
    load[:, :3] = model.elem_mass[:, None] * np.asarray(gravity, dtype=np.float64)
    diag = stiffness.diagonal()
    diag = np.where(diag > 0, diag, 1.0)
    precond = LinearOperator(stiffness.shape, matvec=lambda x: x / diag)
    with one_blas_thread():
        q, info = cg(stiffness, load.ravel(), rtol=rtol, atol=0.0, maxiter=20000, M=precond)
    if info != 0:
        raise RuntimeError(f"static equilibrium: conjugate gradients did not converge ({info})")
    q = q.reshape(n, 6)
    return q[:, :3], q[:, 3:]


def rotvec_to_quat(theta):
    angle = np.linalg.norm(theta, axis=1, keepdims=True)
    half = 0.5 * angle
    safe = np.where(angle > 0, angle, 1.0)
    return np.concatenate([np.cos(half), theta * np.where(angle > 0, np.sin(half) / safe, 0.5)], axis=1)
