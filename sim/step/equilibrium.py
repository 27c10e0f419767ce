"""Static equilibrium of a wall under its own weight, by sparse linear solves.

The wall is built unloaded (bonds at rest length) and would sag and sway for a long while before
settling; a dynamic settle alone leaves a residual sway that breaks the weakest bonds (p ~ 0.001).
Linearising every force about the packing gives K q = f with q = (u, theta) per element: K is the
bonds', twists' and anchors' stiffness (sim/build/stiffness.py), f the elements' weights. The
contacts the sag presses together and the floor under the bottom band join it as compression-only
springs (sim/step/equilibrium_contacts.py). K is symmetric positive definite. What the
linearisation leaves (second order in the rotations) the settle removes with one Newton step on the
engine's own forces (`StaticSolve.correction`, sim/step/settle.py). The multigrid's aggregates
are taken once per wall (sim/step/multigrid.py); its finest level is smoothed, and multiplied by
K, on every core (sim/step/equilibrium_kernels.py).
"""
from __future__ import annotations

import numpy as np

from sim.build.blas import one_blas_thread
from sim.build.pages import small_pages
from sim.step.multigrid import Multigrid


# the coarsest multigrid level keeps up to 1/16 of the elements as aggregates (6 dof each), at
# least 600 and at most 64000, and is solved directly: a large coarse level costs one sparse
# factorisation but saves CG iterations (10^5 elements: 2 levels, 24 iterations to 1e-10, against
# 65 with 3 levels and a 1128-unknown coarse level). Aggregates hold ~20 elements, so walls up to
# ~10^6 elements get two levels: at most 6000 gave the 10^6 wall (244 x 2 m) three and 10 + 32 CG
# iterations and 10 in the Newton step, 64000 gives 6 + 9 and 4 (equilibrium 159 -> 110 s; the
# 50,000-aggregate coarse level's factor adds ~0.8 GB: peak 11.1 GiB); 3 x 10^5: 10 + 31 -> 6 + 9.
# Two or four level-1 sweeps on three levels did not do it (28 and 26 for the 31)
COARSE_FRACTION, COARSE_MIN, COARSE_MAX = 1.0 / 16.0, 600, 64000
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
    time: no second copy of K (4 GB at 10^6 elements). On every core where Taichi runs on a CPU
    (sim/step/equilibrium_kernels.py; 10^6 elements: 5.6 s in numpy), for walls from
    sim.runtime.CPU_KERNELS_MIN_ELEMENTS on."""
    from sim.step import equilibrium_kernels
    if equilibrium_kernels.available(len(scale)):
        equilibrium_kernels.scale_blocks(matrix, scale)
        return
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


# the coarse level is symmetric positive definite: factorised in SuperLU's symmetric mode (no
# pivoting, minimum degree on A + A^T), 10^5 wall: 0.82 s and 16 ms a solve against 1.35 s and
# 25 ms with the default column ordering (10.3e6 against 18.5e6 factor entries)
COARSE_LU = dict(permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True})
COARSE_SOLVER = ("splu", COARSE_LU)  # in pyamg's form


def coarse_options(n_elements: int) -> dict:
    """The coarse level: at most COARSE_FRACTION of the elements as aggregates, solved directly."""
    return dict(max_coarse=int(np.clip(COARSE_FRACTION * n_elements, COARSE_MIN, COARSE_MAX)),
                coarse_solver=COARSE_SOLVER)


# CG's relative residual on the scaled system. The linear model is itself only first order in the
# rotations (up to 3e-3 rad on the 10^5 wall), so the settle follows it with a Newton step on the
# engine's own forces (`correction`), and a tighter solve buys nothing: from 1e-3 (9 iterations on
# the 10^5 wall) or 1e-6 (19) the wall moves equally fast after the correction (2.6e-4 m/s at the
# most, 20 steps on). Tests that compare against the linear model itself pass a tighter rtol.
EQUILIBRIUM_RTOL = 1e-3
# the first solve (bonds only) only says which contacts press: at 0.3 (7 iterations), 1e-2 (12) and
# 1e-3 (15) the next round changes the same 4 % of them
PREDICT_RTOL = 0.3
# the active set is settled once at most this fraction of its springs change in a round, or after
# this many rounds; the rest is left to the dynamic settle. On the 10^5 wall the first round with
# contacts changes 4 % of them (1454 of 34327) and the next 10: the settle (before the Newton step
# was added) ended after 300 steps either way
ACTIVE_SET_CHANGED, ACTIVE_SET_ROUNDS = 0.05, 4


def v_cycle(hierarchy, sweeps=None):
    """pyamg's V-cycle as a preconditioner, without `aspreconditioner`'s wrapper: that calls
    `solve`, which takes two residual norms per cycle (two more products with K: a quarter of each
    CG iteration on the 10^5 wall). `sweeps` (sim/step/equilibrium_kernels.py): the finest level's
    smoothing and product on every core, instead of pyamg's and scipy's on one."""
    from scipy.sparse.linalg import LinearOperator
    levels = hierarchy.levels

    def cycle(level, b):
        if level == len(levels) - 1:
            return hierarchy.coarse_solver(levels[level].A, b)
        lv = levels[level]
        x = np.zeros_like(b)
        if level == 0 and sweeps is not None:
            sweeps.forward(x, b)
            x += lv.P @ cycle(level + 1, lv.R @ (b - sweeps.product(x)))
            sweeps.backward(x, b)
            return x
        lv.presmoother(lv.A, x, b)
        x += lv.P @ cycle(level + 1, lv.R @ (b - lv.A @ x))
        lv.postsmoother(lv.A, x, b)
        return x

    return LinearOperator(levels[0].A.shape, matvec=lambda b: cycle(0, np.ravel(b)), dtype=levels[0].A.dtype)


def _hierarchy(scaled, multigrid, sweeps=None):
    """A multigrid hierarchy of the scaled system as it is now, on the wall's aggregates
    (sim/step/multigrid.py). pyamg caches the block diagonal's inverse on the matrix object it is
    given: a fresh object over the same arrays, so a later hierarchy sees a changed K. With
    `sweeps`, pyamg does not smooth the finest level (they do)."""
    from scipy.sparse import bsr_matrix
    matrix = bsr_matrix((scaled.data, scaled.indices, scaled.indptr), shape=scaled.shape, copy=False)
    pre, post = AMG_OPTIONS["presmoother"], AMG_OPTIONS["postsmoother"]
    if sweeps is not None:
        sweeps.refresh()
        pre, post = [None, pre], [None, post]
    return multigrid.hierarchy(matrix, pre, post, COARSE_SOLVER)


def _solve(scaled, hierarchy, rhs, start, rtol, maxiter: int = 2000, strict: bool = True, sweeps=None):
    """CG on the scaled system from `start`, preconditioned by the hierarchy's V-cycle (`sweeps`:
    see `v_cycle`); `strict`: not reaching `rtol` is an error."""
    import pyamg
    from scipy.sparse.linalg import LinearOperator
    residuals = []
    system = scaled if sweeps is None else LinearOperator(scaled.shape, matvec=sweeps.product, dtype=np.float64)
    q, _ = pyamg.krylov.cg(system, rhs, x0=start, tol=rtol, maxiter=maxiter, M=v_cycle(hierarchy, sweeps), residuals=residuals)
    if strict and residuals[-1] > 10.0 * rtol * np.linalg.norm(rhs):
        raise RuntimeError(f"static equilibrium: multigrid CG did not converge (residual {residuals[-1] / np.linalg.norm(rhs):.2g})")
    return q, len(residuals) - 1


# the Newton step on the engine's own forces (StaticSolve.correction) solves to this relative
# residual: 0.1 and 1e-2 leave the 10^5 wall equally still (f32 rounding is what is left)
CORRECTION_RTOL = 0.1
# and stops after this many iterations in any case: each lowers the error's energy (CG), but the
# forces' f32 rounding, which no step removes, can keep the residual's norm up (10^6 wall: above
# its start after 13 iterations)
CORRECTION_MAXITER = 10


def parallel_sweeps(scaled):
    """The finest level's sweeps and products on Taichi's CPU threads
    (sim/step/equilibrium_kernels.py), or None where Taichi is not running on a CPU or the wall is
    smaller than sim.runtime.CPU_KERNELS_MIN_ELEMENTS."""
    from sim.step import equilibrium_kernels
    return equilibrium_kernels.BlockSweeps(scaled) if equilibrium_kernels.available(scaled.shape[0] // 6) else None


class StaticSolve:
    """The loaded wall's static solution (`u`, `theta`: displacements and small rotation vectors,
    (N, 3) each), and the system it came from, kept for a correction.

    K q = f by conjugate gradients preconditioned with aggregation multigrid (pyamg) on the
    symmetrically scaled system (rotations and translations differ by r^2 in stiffness): 10^5
    elements in ~9 s, contacts included, where Jacobi-preconditioned CG took ~7 min. The pressed
    contacts and floor springs join K (sim/step/equilibrium_contacts.py) and it is solved again
    from the last solution until they stop changing. `log(round, iterations, springs, changed)`
    hears of each solve."""

    @small_pages()
    def __init__(self, model, gravity, rtol: float = EQUILIBRIUM_RTOL, with_contacts: bool = True, log=None):
        from sim.step.equilibrium_contacts import ContactSprings
        n = self.n_elements = model.n_elements
        scaled, scale, rhs, modes = scaled_system(model, gravity)
        springs = ContactSprings(model, scaled, scale) if with_contacts else None
        sweeps = parallel_sweeps(scaled)
        q = None
        with one_blas_thread():
            multigrid = Multigrid(scaled, modes, coarse_options(n)["max_coarse"])
            for round_ in range(ACTIVE_SET_ROUNDS + 1):
                # new coarse operators each round: the last ones, with the springs changed under
                # them, took 33 iterations where fresh ones took 12 (10^5 wall, 4 % of the springs
                # changed); the aggregates stay the first round's
                hierarchy = _hierarchy(scaled, multigrid, sweeps)
                load = rhs if springs is None else rhs + springs.load()
                tol = PREDICT_RTOL if springs is not None and round_ == 0 else rtol
                q, iterations = _solve(scaled, hierarchy, load, q, tol, sweeps=sweeps)
                if springs is None:
                    break
                pressed = springs.pressed((q * scale).reshape(n, 6)[:, :3])
                changed = springs.changes(*pressed)
                if log is not None:
                    log(round_, iterations, springs.count, changed)
                if round_ == ACTIVE_SET_ROUNDS or (round_ and changed <= ACTIVE_SET_CHANGED * springs.count):
                    break  # K stays the one solved, which the hierarchy and a correction need
                springs.update(scaled, *pressed)
        self._scaled, self._scale, self._hierarchy, self._sweeps = scaled, scale, hierarchy, sweeps
        q = (q * scale).reshape(n, 6)
        self.u, self.theta = q[:, :3], q[:, 3:]

    @small_pages()
    def correction(self, force, torque, rtol: float = CORRECTION_RTOL):
        """(du, dtheta) that cancel a residual `force` and `torque` (N, 3) on the elements to first
        order: one Newton step, K dq = residual, on the last system and hierarchy."""
        residual = np.concatenate([force, torque], axis=1).ravel() * self._scale
        with one_blas_thread():
            x, _ = _solve(self._scaled, self._hierarchy, residual, None, rtol, CORRECTION_MAXITER, strict=False,
                          sweeps=self._sweeps)
        dq = (x * self._scale).reshape(self.n_elements, 6)
        return dq[:, :3], dq[:, 3:]


# Greenhill's column: a column clamped at its base and free at its top buckles under its own weight
# q per unit length once q H^3 > 7.837 EI
GREENHILL_SELF_WEIGHT = 7.837


def self_weight_buckling_height(model, u) -> float | None:
    """The height (m) above which the wall, clamped at its base by its anchors, buckles out of its
    plane under its own weight; None for a wall that does not sag (no gravity) or has no anchors.

    A column of height H under its own weight shortens by rho g H^2 / (2 E): the static solution's
    sag (`u`, the top band's against the anchored base's, down y) gives the packing's
    effective modulus E, and Greenhill's column with the wall's depth t as its thickness (bending
    stiffness E t^3 / 12 and weight rho g t per unit width) gives
    H_cr = (7.837 E t^2 / (12 rho g))^(1/3) = (7.837 t^2 H^2 / (24 sag))^(1/3): rho and g cancel.
    The paper's material and depth give 2.76 m (E = 1.2e8 Pa from any wall's sag). Measured
    (2026-12-17, no ball, 1.5 s after the settle): a 1 x 2 m wall stands (its top sways by < 0.5 mm),
    a 1 x 3 m wall's top leans 21.6 mm out of its plane and a 1 x 6 m wall's 45.8 mm, both
    accelerating; the linear static solve knows nothing of it (the weight's lever arm as the wall
    leans is second order), so a wall past this height still comes out of it looking at rest."""
    wall, anchored = model.scene.wall, np.asarray(model.anchor_elem)
    if wall is None or not len(anchored):
        return None
    height = model.elem_pos0[:, 1]  # a wall stands along y (WallSpec); no weight down y, no sag
    top = height > height.max() - 2.0 * model.elem_radius
    span = float(height[top].mean() - height[anchored].mean())
    sag = float(u[anchored, 1].mean() - u[top, 1].mean())
    if span <= 0.0 or sag <= 0.0:
        return None
    depth = float(wall.size_m[2])
    return (GREENHILL_SELF_WEIGHT * depth ** 2 * span ** 2 / (24.0 * sag)) ** (1.0 / 3.0)


def buckling_warning(model) -> str | None:
    """What to tell a user whose wall is taller than `self_weight_buckling_height` (kept in
    model.info["buckling_height_m"] by the settle's static solve), else None."""
    limit, wall = model.info.get("buckling_height_m"), model.scene.wall
    if limit is None or wall is None or wall.size_m[1] <= limit:
        return None
    return (f"the wall is {wall.size_m[1]:.3g} m tall, but a wall of this material {wall.size_m[2]:.3g} m deep buckles out "
            f"of its plane under its own weight above ~{limit:.2f} m (estimated from its sag): it will lean and "
            f"topple by itself, without a hit; make it lower or deeper (wall.size_m), or stiffer "
            f"(material.bond_stiffness_n_m), or turn gravity off (sim.gravity_m_s2 = [0, 0, 0])")


def static_equilibrium(model, gravity, rtol: float = EQUILIBRIUM_RTOL, with_contacts: bool = True, log=None):
    """Displacements u (N, 3) and small rotation vectors theta (N, 3) of the loaded wall (StaticSolve)."""
    solve = StaticSolve(model, gravity, rtol, with_contacts, log)
    return solve.u, solve.theta


def rotvec_to_quat(theta):
    """(N, 4) unit quaternions (w, x, y, z) of rotation vectors theta (N, 3)."""
    angle = np.linalg.norm(theta, axis=1, keepdims=True)
    half = 0.5 * angle
    safe = np.where(angle > 0, angle, 1.0)
    return np.concatenate([np.cos(half), theta * np.where(angle > 0, np.sin(half) / safe, 0.5)], axis=1)
