"""Static equilibrium of a wall under its own weight, by one sparse linear solve.

The wall is built unloaded (bonds at rest length) and would sag and sway for a long while before
settling; a dynamic settle alone leaves a residual sway that breaks the weakest bonds (p ~ 0.001).
Linearising every force about the packing gives K q = f with q = (u, theta) per element: K is the
bonds', twists' and anchors' stiffness (sim/build/stiffness.py), f the elements' weights. Contacts
are absent (no overlaps in the packing); the floor, which the anchored bottom band rests on, is
left to the short dynamic settle that follows. K is symmetric positive definite.
"""
from __future__ import annotations

import numpy as np

from sim.build.blas import one_blas_thread
from sim.build.pages import small_pages


# the coarsest multigrid level keeps up to 1/16 of the elements as aggregates (6 dof each), at
# least 600 and at most 6000, and is solved directly: a large coarse level costs one sparse
# factorisation but saves CG iterations (10^5 elements: 2 levels, 24 iterations to 1e-10, against
# 65 with 3 levels and a 1128-unknown coarse level)
COARSE_FRACTION, COARSE_MIN, COARSE_MAX = 1.0 / 16.0, 600, 6000
# Plain (unsmoothed) aggregation with the rigid modes as they are, one forward block Gauss-Seidel
# sweep before the coarse solve and one backward after (a symmetric V-cycle, as CG needs). On the
# 10^5 wall, against pyamg's defaults (smoothed prolongation, candidates improved by relaxation,
# symmetric sweeps): setup 10.4 -> 0.9 s, 23 -> 39 iterations at 0.46 s instead of 1.0 s, 33.8 ->
# 18.8 s in all, the same solution to 1e-10 (python bench/equilibrium_solver.py, 2026-12-16)
AMG_OPTIONS = dict(smooth=None, improve_candidates=None,
                   presmoother=("block_gauss_seidel", {"sweep": "forward"}),
                   postsmoother=("block_gauss_seidel", {"sweep": "backward"}))


def rigid_modes(model) -> np.ndarray:
    """(6N, 6): the wall's rigid translations and rotations, the near-null space that smoothed
    aggregation must keep on its coarse levels (anchors make them only nearly free)."""
    n = model.n_elements
    x = model.elem_pos0 - model.elem_pos0.mean(axis=0)
    modes = np.zeros((n, 6, 6))
    for k in range(3):
        e = np.zeros(3)
        e[k] = 1.0
        modes[:, k, k] = 1.0                    # translation along e
        modes[:, :3, 3 + k] = np.cross(e, x)    # rotation about e: u = e x x, theta = e
        modes[:, 3 + k, 3 + k] = 1.0
    return modes.reshape(6 * n, 6)


def _scale_blocks(matrix, scale, chunk: int = 1 << 20):
    """D K D in place on a 6 x 6 block matrix (D = diag(scale), (N, 6)), a chunk of blocks at a
    time: no second copy of K (4 GB at 10^6 elements)."""
    row = np.repeat(np.arange(len(scale)), np.diff(matrix.indptr))
    for start in range(0, len(row), chunk):
        rows, cols = row[start:start + chunk], matrix.indices[start:start + chunk]
        matrix.data[start:start + chunk] *= scale[rows][:, :, None] * scale[cols][:, None, :]


def scaled_system(model, gravity):
    """The system the multigrid solves: (D K D, D, D f, D^-1 B) with D = diag(K)^-1/2 as a (6N,)
    vector, f the elements' weights and B the rigid modes (q = D x solves K q = f)."""
    n = model.n_elements
    scaled = model.take_stiffness()  # the stability bound's K when it was assembled for it: scaled in place
    diag = scaled.diagonal()
    scale = 1.0 / np.sqrt(np.where(diag > 0, diag, 1.0))
    _scale_blocks(scaled, scale.reshape(n, 6))
    load = np.zeros((n, 6))
    load[:, :3] = model.elem_mass[:, None] * np.asarray(gravity, dtype=np.float64)
    return scaled, scale, load.ravel() * scale, rigid_modes(model) / scale[:, None]


def coarse_options(n_elements: int) -> dict:
    """The coarse level: at most COARSE_FRACTION of the elements as aggregates, solved directly."""
    return dict(max_coarse=int(np.clip(COARSE_FRACTION * n_elements, COARSE_MIN, COARSE_MAX)), coarse_solver="splu")


# CG's relative residual on the scaled system: on the 10^5 wall 1e-6 takes 25 iterations against 39
# for 1e-10, and its displacements differ from 1e-10's by at most 1.4e-10 m (of 5 mm): 3000x below
# an f32 position's rounding there (4.8e-7 m at 7 m), and the settle that follows takes over
EQUILIBRIUM_RTOL = 1e-6


@small_pages()
def static_equilibrium(model, gravity, rtol: float = EQUILIBRIUM_RTOL):
    """Displacements u (N, 3) and small rotation vectors theta (N, 3) of the loaded wall.

    K q = f by conjugate gradients preconditioned with aggregation multigrid (pyamg) on the
    symmetrically scaled system (rotations and translations differ by r^2 in stiffness): 10^5
    elements in ~14 s where Jacobi-preconditioned CG took ~7 min."""
    import pyamg
    scaled, scale, rhs, modes = scaled_system(model, gravity)
    with one_blas_thread():
        solver = pyamg.smoothed_aggregation_solver(scaled, B=modes, **coarse_options(model.n_elements), **AMG_OPTIONS)
        residuals = []
        q = solver.solve(rhs, tol=rtol, accel="cg", maxiter=2000, residuals=residuals)
    if residuals[-1] > rtol * residuals[0] * 10.0:
        raise RuntimeError(f"static equilibrium: multigrid CG did not converge (residual {residuals[-1] / residuals[0]:.2g})")
    q = (q * scale).reshape(model.n_elements, 6)
    return q[:, :3], q[:, 3:]


def rotvec_to_quat(theta):
    angle = np.linalg.norm(theta, axis=1, keepdims=True)
    half = 0.5 * angle
    safe = np.where(angle > 0, angle, 1.0)
    return np.concatenate([np.cos(half), theta * np.where(angle > 0, np.sin(half) / safe, 0.5)], axis=1)
