"""The stability bound of the explicit step: the largest dt velocity Verlet stays stable at.

Verlet is stable for an undamped linear system while dt < 2 / omega_max, omega_max^2 being the
largest eigenvalue of M^-1/2 K M^-1/2. The bound here is built from three parts:

- the bonded network, exactly: the largest eigenvalue of the mass-weighted stiffness of every gap
  spring (with its lever arms, so rotation and translation couple as they do in the kernel), twist
  spring and anchor, at the packing, by Lanczos iteration (scipy's eigsh on the block-sparse
  stiffness of sim/build/stiffness.py: O(bonds) memory, never a dense matrix);
- contacts, which come and go, as an upper bound: every element pressed by up to 12 neighbours,
  a ball and the floor at once (Gershgorin), added to the bonds' eigenvalue (Weyl's inequality:
  lambda_max(A + B) <= lambda_max(A) + lambda_max(B));
- the dashpots and Cundall's local damping, which lower the bound: a damped mode of ratio zeta
  is stable for dt < 2 / omega (sqrt(1 + zeta^2) - zeta), and local damping can add alpha x |F|
  to a force (stiffness x (1 + alpha)).

The earlier estimate took the single longest bond as every element's lever arm and summed every
spring on an element (Gershgorin on all of it); it was 1.7-1.8x below the largest stable step
measured (BENCHMARKS.md, Stability). This one follows the network's real modes.
"""
from __future__ import annotations

import math

import numpy as np

from sim.build.blas import one_blas_thread
from sim.build.pages import small_pages

CONTACT_NEIGHBOURS = 12   # touching neighbours of a sphere among equal spheres (kissing number)
LANCZOS_TOL = 1e-4        # relative accuracy of the eigenvalue; the result is raised by 10x this
GERSHGORIN_ONLY_ABOVE = 2_000_000  # bonds: beyond this the per-element Gershgorin bound alone (no eigensolve)


def _bond_operator(model, inv_sqrt_mass, inv_sqrt_inertia):
    """y = D K D x for the bonded network, D = M^-1/2 (6 dof per element: translation, rotation),
    K assembled as 6 x 6 blocks (sim/build/stiffness.py): one sparse product per Lanczos step."""
    import scipy.sparse.linalg as sla
    n = model.n_elements
    scale = np.concatenate([np.repeat(inv_sqrt_mass[:, None], 3, 1), np.repeat(inv_sqrt_inertia[:, None], 3, 1)], 1).ravel()
    stiffness = model.stiffness()  # kept for the static equilibrium, which takes it

    def matvec(x):
        return scale * (stiffness @ (scale * np.asarray(x).ravel()))

    return sla.LinearOperator((6 * n, 6 * n), matvec=matvec, dtype=np.float64)


def _bond_eigenvalue_gershgorin(model, lever2):
    """The previous per-element bound of the bonds alone (rad^2/s^2), with each element's own lever arms."""
    mat = model.scene.material
    n = model.n_elements
    ends = model.bond_pairs.reshape(-1)
    per_elem = np.bincount(ends, minlength=n).astype(float)
    arm2 = np.bincount(ends, np.repeat(lever2, 2), minlength=n)
    anchored = np.zeros(n)
    anchored[model.anchor_elem] = 1.0
    k_trans = (per_elem + anchored) * mat.bond_stiffness_n_m
    k_rot = mat.bond_stiffness_n_m * arm2 + per_elem * mat.bond_twist_stiffness_n_m_rad
    return float(np.max(np.maximum(2.0 * k_trans / model.elem_mass, 2.0 * k_rot / model.elem_inertia)))


def bonded_eigenvalue(model) -> float:
    """Largest eigenvalue (rad^2/s^2) of the bonded network's mass-weighted stiffness."""
    if model.n_bonds == 0:
        return 0.0
    lever2 = np.sum(model.bond_attach[:, 0] ** 2, axis=1)
    if model.n_bonds > GERSHGORIN_ONLY_ABOVE or 6 * model.n_elements < 12:
        return _bond_eigenvalue_gershgorin(model, lever2)
    import scipy.sparse.linalg as sla
    op = _bond_operator(model, 1.0 / np.sqrt(model.elem_mass), 1.0 / np.sqrt(model.elem_inertia))
    try:
        # a fixed start vector: the same wall gives the same bound (determinism)
        v0 = np.random.default_rng(0).standard_normal(6 * model.n_elements)
        with one_blas_thread():
            lam = float(sla.eigsh(op, k=1, which="LA", tol=LANCZOS_TOL, v0=v0, return_eigenvectors=False)[0])
    except sla.ArpackNoConvergence:
        return _bond_eigenvalue_gershgorin(model, lever2)
    # a Ritz value is at most the true eigenvalue: raise it past Lanczos' tolerance
    return lam * (1.0 + 10.0 * LANCZOS_TOL)


@small_pages()
def stable_dt(model) -> float:
    """The step bound (s) of a model: see the module docstring."""
    scene, mat = model.scene, model.scene.material
    contacts = min(CONTACT_NEIGHBOURS, model.n_elements - 1) + (1 if scene.shots else 0)
    m_min = float(model.elem_mass.min())
    floor_k = scene.floor.stiffness_n_m if scene.floor.enabled else 0.0
    floor_eta = max(scene.floor.damping_normal_n_s_m, scene.floor.damping_tangential_n_s_m) if scene.floor.enabled else 0.0
    lam_bonds = bonded_eigenvalue(model)
    # contacts: each of an element's springs enters its own row and a neighbour's (2 x), the floor once
    lam = lam_bonds + (2.0 * contacts * mat.contact_stiffness_n_m + floor_k) / m_min
    lam *= 1.0 + mat.local_damping
    if lam <= 0.0:
        return math.inf
    omega = math.sqrt(lam)
    # the damping matrices have the springs' shape: bonds eta_b / k_b x their eigenvalue
    eta_c = max(mat.contact_damping_normal_n_s_m, mat.contact_damping_tangential_n_s_m)
    bond_rate = lam_bonds * mat.bond_damping_n_s_m / mat.bond_stiffness_n_m if mat.bond_stiffness_n_m > 0 else 0.0
    rate = bond_rate + (2.0 * contacts * eta_c + floor_eta) / m_min
    zeta = rate / (2.0 * omega)
    return 2.0 / omega * (math.sqrt(1.0 + zeta * zeta) - zeta)
