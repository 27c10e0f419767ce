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

Walls of up to TIGHT_MAX_ELEMENTS then get a tighter bound from the same facts. Verlet with the
dashpots fed the half-step velocity (as the kernels do) is stable while

    M - (h/2) C - (h^2/4) K  is positive definite

(the discrete energy argument; for one mode it is the dt < 2 / omega (sqrt(1 + zeta^2) - zeta)
above, and tests/test_stability.py checks it on random systems). Adding the two parts' largest
eigenvalues, as the bound above does, pairs the spin modes' stiffness with the contacts' normal
dashpots, which cannot turn an element. Here each contact, the floor and the ball are bounded by
a diagonal matrix of their own (a pair's normal spring and dashpot act along the centre line, so
on the translations only; its tangential dashpot is split between translation and rotation), the
bonds' dashpots by eta_b / k_b K (twist springs have none), and the step is the largest h at which
the largest eigenvalue of (h/2) C + (h^2/4) K, mass-weighted, with the contacts' diagonal, is 1
(Lanczos at each try of a bisection on h). The paper wall: 40.0 -> 43.3 us.
"""
from __future__ import annotations

import math

import numpy as np

from sim.build.blas import one_blas_thread
from sim.build.pages import small_pages

CONTACT_NEIGHBOURS = 12   # touching neighbours of a sphere among equal spheres (kissing number)
LANCZOS_TOL = 1e-4        # relative accuracy of the eigenvalue; the result is raised by 10x this
GERSHGORIN_ONLY_ABOVE = 2_000_000  # bonds: beyond this the per-element Gershgorin bound alone (no eigensolve)
TIGHT_MAX_ELEMENTS = 20_000  # walls up to this get the tighter bound (~10 eigensolves: 0.2 s at 2048
                             # elements; at 10^5 they would add ~20 s to a build that must stay under 30)
TIGHT_BISECTIONS = 10        # on log h between half and twice the Weyl bound: 0.14 % apart at the end
TANGENTIAL_SPLIT = 3.0       # a tangential dashpot's |a + b|^2 <= (1 + t) |a|^2 + (1 + 1/t) |b|^2 per
                             # pair of its four terms: weight t on the rotations, which bound the step


def _bond_operator(model, inv_sqrt_mass, inv_sqrt_inertia):
    """y = D K D x for the bonded network, D = M^-1/2 (6 dof per element: translation, rotation),
    K assembled as 6 x 6 blocks (sim/build/stiffness.py): one sparse product per Lanczos step."""
    import scipy.sparse.linalg as sla
    n = model.n_elements
    scale = np.concatenate([np.repeat(inv_sqrt_mass[:, None], 3, 1), np.repeat(inv_sqrt_inertia[:, None], 3, 1)], 1).ravel()
    stiffness = model.stiffness()  # kept for the static equilibrium, which takes it
    from sim.build.stiffness_kernels import BlockProduct
    from sim.runtime import cpu_kernels_for
    # on every core where Taichi runs on a CPU: most of the eigensolve is these products
    product = BlockProduct(stiffness) if cpu_kernels_for(n) else stiffness.dot

    def matvec(x):
        return scale * product(scale * np.asarray(x).ravel())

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
    weyl = weyl_stable_dt(model)
    if model.n_bonds == 0 or not 2 <= model.n_elements <= TIGHT_MAX_ELEMENTS \
            or model.n_bonds > GERSHGORIN_ONLY_ABOVE or not math.isfinite(weyl):
        return weyl
    with one_blas_thread():
        return tight_stable_dt(model, weyl)


def _contacts(model) -> int:
    """Contacts one element may have at once: its touching neighbours and a ball."""
    return min(CONTACT_NEIGHBOURS, model.n_elements - 1) + (1 if model.scene.shots else 0)


def contact_diagonal(model, h: float) -> np.ndarray:
    """(6N,) a diagonal D with (h/2) C_c + (h^2/4) K_c <= D, mass-weighted, for the worst contacts:
    every element touching _contacts() others and the floor. Per pair of elements i, j along n:
    the normal spring and dashpot (e . (x_j - x_i))^2 <= 2 (e . x_i)^2 + 2 (e . x_j)^2, on the
    translations along n; the tangential dashpot's slip (v_j - v_i) - r (w_i + w_j) x n split over its
    four terms with weights 1 (translations) and t (rotations), across n. The normal and tangential
    parts act on orthogonal directions: an element's translation takes the larger of the two."""
    scene, mat, fl = model.scene, model.scene.material, model.scene.floor
    r, t = model.elem_radius, TANGENTIAL_SPLIT
    spread = 2.0 + 2.0 * t                      # (sum of the weights) of a pair's four terms
    normal = 2.0 * (0.25 * h * h * mat.contact_stiffness_n_m + 0.5 * h * mat.contact_damping_normal_n_s_m)
    tangential = 0.5 * h * mat.contact_damping_tangential_n_s_m
    per_translation = _contacts(model) * max(normal, spread * tangential)
    per_rotation = _contacts(model) * spread / t * tangential * r * r
    if fl.enabled:  # the floor is fixed: its normal term alone; its tangential slip v - r w x y split in two
        per_translation += max(0.25 * h * h * fl.stiffness_n_m + 0.5 * h * fl.damping_normal_n_s_m,
                               (1.0 + 1.0 / t) * 0.5 * h * fl.damping_tangential_n_s_m)
        per_rotation += (1.0 + t) * 0.5 * h * fl.damping_tangential_n_s_m * r * r
    return np.concatenate([np.repeat((per_translation / model.elem_mass)[:, None], 3, 1),
                           np.repeat((per_rotation / model.elem_inertia)[:, None], 3, 1)], 1).ravel()


def tight_stable_dt(model, weyl: float) -> float:
    """The largest h (s) with lambda_max((1 + alpha) [(h/2) C + (h^2/4) K]) <= 1 (module docstring),
    bisected on log h between half and twice the Weyl bound; local damping alpha can scale any
    force by up to 1 + alpha."""
    import scipy.sparse.linalg as sla
    mat = model.scene.material
    bonds = _bond_operator(model, 1.0 / np.sqrt(model.elem_mass), 1.0 / np.sqrt(model.elem_inertia))
    size = 6 * model.n_elements
    v0 = np.random.default_rng(0).standard_normal(size)  # a fixed start: the same wall, the same bound
    eta_over_k = mat.bond_damping_n_s_m / mat.bond_stiffness_n_m if mat.bond_stiffness_n_m > 0 else 0.0

    def stable(h):
        nonlocal v0
        beta = 0.5 * h * eta_over_k + 0.25 * h * h
        diag = contact_diagonal(model, h)
        op = sla.LinearOperator((size, size), dtype=np.float64,
                                matvec=lambda x: beta * bonds.matvec(x) + diag * np.asarray(x).ravel())
        try:
            lam, vec = sla.eigsh(op, k=1, which="LA", tol=LANCZOS_TOL, v0=v0)
        except sla.ArpackNoConvergence:
            return False
        v0 = vec[:, 0]  # the next try starts from this mode: a few iterations
        return (1.0 + mat.local_damping) * float(lam[0]) * (1.0 + 10.0 * LANCZOS_TOL) <= 1.0

    lo, hi = 0.5 * weyl, 2.0 * weyl
    while not stable(lo):  # never seen: the Weyl bound leaves out the tangential dashpots' turn
        lo, hi = 0.5 * lo, lo
        if lo < 1e-3 * weyl:
            return lo
    for _ in range(TIGHT_BISECTIONS):
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if stable(mid) else (lo, mid)
    return lo


def weyl_stable_dt(model) -> float:
    """The bound by Weyl's inequality: the bonds' largest eigenvalue plus the contacts' Gershgorin
    bound, lowered for the dashpots (module docstring)."""
    scene, mat = model.scene, model.scene.material
    contacts = _contacts(model)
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
