"""What makes big walls build fast gives the same answers: tiled Delaunay, stratified packing, the
block stiffness matrix, the multigrid equilibrium and the streamed trajectory."""
import dataclasses
import math

import numpy as np
import pytest

from sim.build.bonds import bond_adjacency, delaunay_edges, tiled_delaunay_edges
from sim.build.model import build_model
from sim.build.packing import pack_box
from sim.build.stiffness import bonded_stiffness, skew
from sim.measure.io import TrajectoryRecorder
from sim.scene.spec import Scene, SimSpec, WallSpec
from sim.step.equilibrium import static_equilibrium

R = 0.017


def wall_box(n):
    side = math.sqrt(n / 2048.0)
    lo = np.array([-side / 2, R, -0.04])
    return lo, np.array([side / 2, side, 0.04])


@pytest.fixture(scope="module")
def packed_8k():
    lo, hi = wall_box(8192)
    return pack_box(8192, R, lo, hi, seed=3, method="stratified", on_cores=False)


@pytest.mark.parametrize("on_cores", [False, True], ids=["numpy", "taichi"])
def test_stratified_packing_has_no_overlap_and_is_deterministic(packed_8k, on_cores):
    """numpy's sweeps and the Taichi kernel's (sim/build/packing_kernels.py): no overlap, inside
    the box, the same bits twice, and the same sweeps as each other."""
    lo, hi = wall_box(8192)
    if on_cores:
        _on_cpu()
    packed = pack_box(8192, R, lo, hi, seed=3, method="stratified", on_cores=on_cores)
    assert packed.achieved == 8192 and packed.removed == 0
    assert packed.min_distance >= 2 * R * (1 - 1e-8)
    assert np.all(packed.positions >= lo) and np.all(packed.positions <= hi)
    assert packed.iterations < 400  # the relaxed packing needs ~600 sweeps
    again = pack_box(8192, R, lo, hi, seed=3, method="stratified", on_cores=on_cores)
    assert np.array_equal(again.positions, packed.positions)
    # the same pushes in another order: the same packing to rounding, sweep for sweep
    assert abs(packed.iterations - packed_8k.iterations) <= 2
    assert np.abs(packed.positions - packed_8k.positions).max() < 1e-3 * R


@pytest.mark.parametrize("on_cores", [False, True], ids=["numpy", "taichi"])
def test_coincident_centres_are_pushed_apart(monkeypatch, on_cores):
    """Two centres drawn on the same spot get a seeded random direction (the kernel's sweep hands
    that one to numpy's), and the packing still ends with no overlap."""
    import sim.build.packing as packing
    if on_cores:
        _on_cpu()
    drawn = packing._stratified

    def on_top(count, lo, hi, rng):
        pos = drawn(count, lo, hi, rng)
        pos[1] = pos[0]
        return pos

    monkeypatch.setattr(packing, "_stratified", on_top)
    lo, hi = wall_box(4000)
    packed = pack_box(4000, R, lo, hi, seed=3, method="stratified", on_cores=on_cores)
    assert packed.removed == 0 and packed.min_distance >= 2 * R * (1 - 1e-8)


def test_the_packing_kernels_candidates_are_the_k_d_trees_pairs(packed_8k):
    from scipy.spatial import cKDTree
    from sim.build.packing_kernels import Sweeps
    _on_cpu()
    lo, hi = wall_box(8192)
    pos = packed_8k.positions
    listed = Sweeps(pos, 3 * R, lo, hi).pairs()
    tree = cKDTree(pos).query_pairs(3 * R, output_type="ndarray")
    key = lambda p: np.sort(p[:, 0].astype(np.int64) * len(pos) + p[:, 1])
    assert len(tree) > 4 * len(pos) and np.array_equal(key(listed), key(tree))


def test_auto_packing_keeps_the_relaxed_one_for_the_papers_wall():
    lo, hi = wall_box(2048)
    a = pack_box(2048, R, lo, hi, seed=1)
    b = pack_box(2048, R, lo, hi, seed=1, method="relax")
    assert np.array_equal(a.positions, b.positions)


def test_tiled_delaunay_gives_the_same_short_edges_as_one_piece(packed_8k):
    pos = packed_8k.positions
    whole = delaunay_edges(pos)
    tiled = tiled_delaunay_edges(pos, halo=8 * R, tile_elements=1024)  # 8 tiles

    def short(e):
        return e[np.linalg.norm(pos[e[:, 1]] - pos[e[:, 0]], axis=1) <= 4 * R]
    assert np.array_equal(short(whole), short(tiled))
    # tiles smaller than their halo take their points from tiles two away too
    small_tiles = tiled_delaunay_edges(pos, halo=20 * R, tile_elements=128)
    assert np.array_equal(short(whole), short(small_tiles))
    assert len(short(whole)) > 6 * 8192  # ~12 bonds per element: a real network, not an empty one


def small_model():
    return build_model(Scene(wall=WallSpec(size_m=(0.3, 0.3, 0.08), elements=180), sim=SimSpec(dt_s=2e-5)),
                       with_cells=False)


@pytest.mark.parametrize("on_cpu_kernel", [False, True], ids=["numpy", "taichi"])
def test_block_stiffness_equals_the_bonds_energy_hessian(on_cpu_kernel):
    """x^T K x = sum of k |J x|^2 + k_t (twist)^2 + anchors k |u|^2, for random x, from numpy's
    assembly and from the Taichi kernel's (sim/build/stiffness_kernels.py)."""
    model = small_model()
    mat = model.scene.material
    if on_cpu_kernel:
        _on_cpu()
    K = bonded_stiffness(model, on_cpu_kernel)
    a, b = model.bond_pairs.T
    ra, rb = model.bond_attach[:, 0], model.bond_attach[:, 1]
    axis = ra / np.linalg.norm(ra, axis=1, keepdims=True)
    rng = np.random.default_rng(0)
    for _ in range(3):
        x = rng.standard_normal(6 * model.n_elements)
        u, th = x.reshape(-1, 6)[:, :3], x.reshape(-1, 6)[:, 3:]
        gap = u[b] - u[a] + np.cross(th[b], rb) - np.cross(th[a], ra)
        twist = np.einsum("ij,ij->i", th[b] - th[a], axis)
        energy2 = mat.bond_stiffness_n_m * (gap ** 2).sum() + mat.bond_twist_stiffness_n_m_rad * (twist ** 2).sum() \
            + mat.bond_stiffness_n_m * (u[model.anchor_elem] ** 2).sum()
        assert x @ (K @ x) == pytest.approx(energy2, rel=1e-10)
    assert abs(K - K.T).max() == 0.0
    assert np.allclose(skew(np.array([[1.0, 2.0, 3.0]]))[0] @ [4.0, 5.0, 6.0], np.cross([1, 2, 3], [4, 5, 6]))


def test_the_stiffness_kernel_writes_numpys_matrix_row_by_row(tall_model):
    """The Taichi assembly has numpy's block pattern and values (summed in another order: to
    rounding), and falls back to numpy where a row's bonds are not in column order."""
    from sim.build import stiffness_kernels
    _on_cpu()
    model = tall_model
    kernel, numpy = bonded_stiffness(model, True), bonded_stiffness(model, False)
    assert np.array_equal(kernel.indptr, numpy.indptr) and np.array_equal(kernel.indices, numpy.indices)
    assert np.abs(kernel.data - numpy.data).max() < 1e-14 * np.abs(numpy.data).max()
    assert np.array_equal(kernel.data, bonded_stiffness(model, True).data)  # the same bits again
    order = np.random.default_rng(0).permutation(model.n_bonds)  # bonds out of column order
    shuffled = dataclasses.replace(model, bond_pairs=model.bond_pairs[order], bond_attach=model.bond_attach[order],
                                   adjacency=bond_adjacency(model.bond_pairs[order], model.n_elements))
    assert stiffness_kernels.row_pattern(shuffled) is None
    assert abs(bonded_stiffness(shuffled, True) - numpy).max() < 1e-14 * np.abs(numpy.data).max()


def test_multigrid_equilibrium_balances_the_weight():
    model = small_model()
    g = np.array([0.0, -9.81, 0.0])
    u, theta = static_equilibrium(model, g, rtol=1e-7, with_contacts=False)
    q = np.concatenate([u, theta], axis=1).ravel()
    load = np.zeros((model.n_elements, 6))
    load[:, :3] = model.elem_mass[:, None] * g
    residual = bonded_stiffness(model) @ q - load.ravel()
    assert np.linalg.norm(residual) <= 1e-6 * np.linalg.norm(load)
    # the anchors carry the whole weight
    anchor_force = model.scene.material.bond_stiffness_n_m * u[model.anchor_elem].sum(axis=0)
    assert anchor_force == pytest.approx(model.elem_mass.sum() * g, rel=1e-6, abs=1e-6)
    assert u[:, 1].min() < 0  # it sags


def test_contacts_and_the_floor_join_the_equilibrium_where_they_press(monkeypatch):
    """With contacts, the bonds' forces K q balance the weights and every pressed contact's and
    floor contact's spring force, k x its overlap (computed here from the geometry, not from the
    springs' matrix): the active set has settled, every other candidate is apart, and the anchors
    and the floor together carry the whole weight (the pairs' forces cancel)."""
    import sim.step.equilibrium as equilibrium
    from sim.step.equilibrium_contacts import ContactSprings
    monkeypatch.setattr(equilibrium, "ACTIVE_SET_CHANGED", 0.0)  # rounds until nothing changes
    model = small_model()
    n, g = model.n_elements, np.array([0.0, -9.81, 0.0])
    rounds = []
    u, theta = static_equilibrium(model, g, rtol=1e-7, log=lambda *args: rounds.append(args))
    assert rounds[-1][3] == 0
    springs = ContactSprings(model, bonded_stiffness(model), np.ones(6 * n))  # its candidates
    a, b = springs.pairs.T
    overlap = -(springs.gap0 + np.einsum("mi,mi->m", springs.axis, u[b] - u[a]))
    floor_dip = -(springs.floor_gap0 + u[springs.floor_elem, 1])
    assert (overlap > 0).sum() > 0.05 * n and (floor_dip > 0).sum() > 0  # the sag presses them
    k_c, k_f = model.scene.material.contact_stiffness_n_m, model.scene.floor.stiffness_n_m
    push = k_c * np.clip(overlap, 0.0, None)[:, None] * springs.axis  # on b, away from a
    contact = np.zeros((n, 6))
    for k in range(3):
        contact[:, k] = np.bincount(b, push[:, k], minlength=n) - np.bincount(a, push[:, k], minlength=n)
    contact[springs.floor_elem, 1] += k_f * np.clip(floor_dip, 0.0, None)
    weight = np.zeros((n, 6))
    weight[:, :3] = model.elem_mass[:, None] * g
    q = np.concatenate([u, theta], axis=1).ravel()
    residual = bonded_stiffness(model) @ q - weight.ravel() - contact.ravel()
    assert np.linalg.norm(residual) <= 1e-5 * np.linalg.norm(weight)
    support = -model.scene.material.bond_stiffness_n_m * u[model.anchor_elem].sum(axis=0) + contact[:, :3].sum(axis=0)
    assert support == pytest.approx(-model.elem_mass.sum() * g, rel=1e-5, abs=1e-6)
    # without contacts the anchors alone carry it, and the floor band sinks further
    u_bonds, _ = static_equilibrium(model, g, with_contacts=False)
    assert u_bonds[springs.floor_elem, 1].min() < u[springs.floor_elem, 1].min()


@pytest.fixture(scope="module")
def tall_model():
    """A 1.6 m tall wall with no settle (the tests put it in equilibrium themselves); one size, so
    its kernels compile once for both tests."""
    # f64 positions: these tests measure the solve's residual motion, under f32's ~1 mm/s rounding jitter at 1.6 m
    scene = Scene(wall=WallSpec(size_m=(1.0, 1.6, 0.08), elements=3200, settle_s=0.0),
                  sim=SimSpec(dt_s=2e-5, position_precision="f64"))
    model = build_model(scene, with_cells=False)
    model.stable_dt_estimate()
    return model


def test_a_wall_starts_nearly_at_rest_from_the_equilibrium_with_contacts(tall_model):
    """Stepped from the static solution, a wall moves ~10x slower with the contacts in the solve
    than with the bonds alone: their load is no longer left to the dynamic settle."""
    from sim.simulation import Simulation
    from sim.step.state import np_float
    from sim.step.equilibrium import rotvec_to_quat
    model = tall_model
    scene = model.scene
    speeds = {}
    with Simulation(model, arch="cpu") as sim:
        for contacts in (True, False):
            model._stiffness = None
            u, theta = static_equilibrium(model, scene.sim.gravity_m_s2, with_contacts=contacts)
            sim.state.elem_pos.from_numpy((model.elem_pos0 + u).astype(sim.state.np_position))
            sim.state.elem_quat.from_numpy(rotvec_to_quat(theta).astype(np_float()))
            sim.state.elem_vel.fill(0.0)
            sim.state.elem_omega.fill(0.0)
            sim.control.breaking_enabled[None], sim.control.sleep_enabled[None] = 0, 0
            sim.solver.notify_changed("positions")
            sim.solver.step(50)
            speeds[contacts] = np.linalg.norm(sim.state.elem_vel.to_numpy(), axis=1)
    assert np.median(speeds[True]) < 0.1 * np.median(speeds[False])
    assert speeds[True].max() < 0.2 * speeds[False].max()


def test_the_stiffness_is_assembled_once_for_the_bound_and_the_equilibrium(monkeypatch):
    """The stability bound's K goes on to the static equilibrium, which takes it (scales it in
    place): one assembly per model, and the model keeps no K afterwards."""
    import sim.build.stiffness as stiffness
    from sim.build.stability import stable_dt
    calls = []
    real = stiffness.bonded_stiffness
    monkeypatch.setattr(stiffness, "bonded_stiffness", lambda model: calls.append(1) or real(model))
    model = small_model()
    model.info.pop("stable_dt_s", None)
    kept = model.stiffness()
    stable_dt(model)
    assert model.stiffness() is kept and len(calls) == 1
    u, theta = static_equilibrium(model, np.array([0.0, -9.81, 0.0]))
    assert len(calls) == 1 and model._stiffness is None
    assert u[:, 1].min() < 0


def test_small_pages_restore_numpys_huge_page_setting():
    from sim.build.pages import _hugepage_switch, small_pages
    switch = _hugepage_switch()
    if switch is None:
        pytest.skip("this numpy has no huge-page switch")
    before = switch(True)
    try:
        with small_pages():
            assert switch(False) is False  # off inside (switch returns the setting it replaces)
        assert switch(True) is True        # on again after
    finally:
        switch(before)


def test_trajectory_streams_to_disk_and_reads_back_stacked(tmp_path):
    model = small_model()
    rng = np.random.default_rng(1)
    frames = [{"time_s": np.float64(i / 60), "elem_pos": rng.random((2000, 3)), "elem_quat": rng.random((2000, 4)),
               "ball_pos": rng.random((2, 3)), "ball_quat": rng.random((2, 4)), "ball_active": np.array([1, 0], np.int32)}
              for i in range(7)]
    rec = TrajectoryRecorder(tmp_path)
    for f in frames:
        rec.add(f)
    spool = [p for p in tmp_path.iterdir() if p.name.startswith(".trajectory-")]
    # on disk as f32 (a frame, 24 kB, is more than the file buffer), not held in memory
    assert len(spool) == 1 and (spool[0] / "elem_pos").stat().st_size >= 6 * 2000 * 3 * 4
    rec.save(tmp_path / "t.npz", model, {"ball_radius": np.array([0.08, 0.05])})
    assert not any(p.name.startswith(".trajectory-") for p in tmp_path.iterdir())  # spool removed
    with np.load(tmp_path / "t.npz") as data:
        assert data["elem_pos"].shape == (7, 2000, 3) and data["elem_pos"].dtype == np.float32
        assert np.array_equal(data["elem_pos"], np.stack([f["elem_pos"] for f in frames]).astype(np.float32))
        assert np.array_equal(data["time_s"], np.array([f["time_s"] for f in frames], dtype=np.float32))
        assert np.array_equal(data["ball_active"], np.stack([f["ball_active"] for f in frames]))
        assert data["bond_pairs"].shape == model.bond_pairs.shape


def test_the_newton_step_on_the_engines_forces_cancels_most_of_what_the_linear_solve_leaves(tall_model):
    """The static solve is linear in the rotations and stops at a loose residual; one Newton step
    on the kernel's own forces (sim/step/settle.py, start_from_equilibrium) leaves a fraction of
    the force that the linear solution leaves."""
    from sim.simulation import Simulation
    from sim.step.equilibrium import StaticSolve, rotvec_to_quat
    from sim.step.settle import start_from_equilibrium
    from sim.step.state import np_float
    model = tall_model
    scene = model.scene
    with Simulation(model, arch="cpu") as sim:
        state, solver = sim.state, sim.solver
        sim.control.breaking_enabled[None], sim.control.sleep_enabled[None] = 0, 0

        def residual():  # the forces on the pose as it is (one step from rest measures them)
            solver.step(1)
            force = np.linalg.norm(state.elem_force.to_numpy(), axis=1)
            torque = np.linalg.norm(state.elem_torque.to_numpy(), axis=1) / model.elem_radius
            return np.quantile(force, 0.99), np.quantile(torque, 0.99)

        linear = StaticSolve(model, scene.sim.gravity_m_s2)
        state.elem_pos.from_numpy((model.elem_pos0 + linear.u).astype(state.np_position))
        state.elem_quat.from_numpy(rotvec_to_quat(linear.theta).astype(np_float()))
        state.elem_vel.fill(0.0)
        state.elem_omega.fill(0.0)
        solver.notify_changed("positions")
        before = residual()
        model._stiffness = None
        start_from_equilibrium(model, state, solver)
        solver.notify_changed("positions")
        after = residual()
    # 1.6 m wall: the force's 99th percentile 0.20 -> 0.033 N (an element weighs 0.94 N); the
    # torques (0.034 N x r) are small rotations' f32 rounding here, which no step removes
    assert after[0] < 0.3 * before[0] and after[1] < 1.2 * before[1]


def test_a_newton_step_that_raises_the_forces_is_not_kept(tall_model, monkeypatch):
    """Where the correction makes the forces worse (it did on a 12 m wall), the wall starts from
    the static solution as it was: a correction 30x too long here lands on that same pose."""
    import sim.step.equilibrium as equilibrium
    from sim.simulation import Simulation
    from sim.step.settle import start_from_equilibrium
    model = tall_model
    poses = {}
    real = equilibrium.StaticSolve.correction
    with Simulation(model, arch="cpu") as sim:
        sim.control.breaking_enabled[None], sim.control.sleep_enabled[None] = 0, 0
        for factor in (1.0, 30.0):
            monkeypatch.setattr(equilibrium.StaticSolve, "correction",
                                lambda self, f, t, k=factor: tuple(k * x for x in real(self, f, t)))
            model._stiffness = None
            assert start_from_equilibrium(model, sim.state, sim.solver) == 2
            poses[factor] = sim.state.elem_pos.to_numpy()
        plain = equilibrium.StaticSolve(model, model.scene.sim.gravity_m_s2)
    assert np.array_equal(poses[30.0], model.elem_pos0 + plain.u)      # reverted
    assert not np.array_equal(poses[1.0], model.elem_pos0 + plain.u)   # kept


def _buckling_height(size_m, bond_stiffness_n_m=1.0e6):
    """The self-weight buckling height estimated from a wall's static solve (no kernels)."""
    from sim.scene.spec import MaterialSpec
    from sim.step.equilibrium import StaticSolve, self_weight_buckling_height
    scene = Scene(wall=WallSpec(size_m=size_m, elements=round(2048 * size_m[0] * size_m[1]), settle_s=0.0),
                  material=MaterialSpec(bond_stiffness_n_m=bond_stiffness_n_m))
    model = build_model(scene, with_cells=False)
    return model, self_weight_buckling_height(model, StaticSolve(model, scene.sim.gravity_m_s2).u)


def test_a_wall_taller_than_its_self_weight_buckling_height_is_told_so(tall_model):
    """Greenhill's clamped column with the modulus the wall's own sag gives: a material property,
    so walls of one material and depth get the same height whatever their size, and it scales as
    the stiffness^(1/3). Measured without a ball (docstring of self_weight_buckling_height): a
    1 x 2 m wall of the paper's material stands, a 1 x 3 m one leans over, so 2-3 m."""
    from sim.step.equilibrium import buckling_warning
    from sim.step.settle import start_from_equilibrium
    from sim.simulation import Simulation
    with Simulation(tall_model, arch="cpu") as sim:  # the settle's own path stores it
        tall_model._stiffness = None
        start_from_equilibrium(tall_model, sim.state, sim.solver)
    paper = tall_model.info["buckling_height_m"]
    assert 2.0 < paper < 3.0
    assert buckling_warning(tall_model) is None  # 1.6 m tall
    narrow, narrow_limit = _buckling_height((0.3, 3.2, 0.08))
    assert narrow_limit == pytest.approx(paper, rel=0.05)
    narrow.info["buckling_height_m"] = narrow_limit
    message = buckling_warning(narrow)
    assert "3.2 m tall" in message and "wall.size_m" in message and "material.bond_stiffness_n_m" in message
    _, soft = _buckling_height((0.3, 1.0, 0.08), bond_stiffness_n_m=2.0e5)
    assert soft / paper == pytest.approx(0.2 ** (1.0 / 3.0), rel=0.1)


def _on_cpu():
    from sim.runtime import current_arch, init_taichi
    if current_arch() != "x64":
        init_taichi("cpu")


def test_the_parallel_sweeps_are_a_sequential_gauss_seidel_in_their_own_order(tall_model):
    """The static solve's sweeps on every core (sim/step/equilibrium_kernels.py): no part reads
    another's rows, a forward sweep is Gauss-Seidel row by row in `rows` order and a backward one
    in the reverse order, and the product is K x."""
    from sim.step.equilibrium import scaled_system
    from sim.step.equilibrium_kernels import BlockSweeps
    _on_cpu()
    model = tall_model
    model._stiffness = None
    scaled = scaled_system(model, model.scene.sim.gravity_m_s2)[0]
    sweeps = BlockSweeps(scaled)
    n = model.n_elements
    part = np.full(n, -1)
    for p in range(sweeps.parts):
        part[sweeps.rows[sweeps.bounds[p]:sweeps.bounds[p + 1]]] = p
    row_of_block = np.repeat(np.arange(n), np.diff(scaled.indptr))
    mine, theirs = part[row_of_block], part[scaled.indices]
    assert np.all((mine < 0) | (theirs < 0) | (mine == theirs))  # the separator (-1) is between them
    assert sweeps.parts == 4 and 0 < sweeps.separator < n // 4
    assert np.array_equal(np.sort(sweeps.rows), np.arange(n))

    rng = np.random.default_rng(1)
    b, start = rng.standard_normal(6 * n), rng.standard_normal(6 * n)
    dinv = np.linalg.inv(scaled.data[sweeps.diagonal])
    sweeps.refresh()  # the block diagonal's inverse, by Gauss-Jordan in a kernel
    assert np.abs(sweeps.dinv - dinv).max() < 1e-12 * np.abs(dinv).max()

    def gauss_seidel(order):
        x, rhs = start.copy().reshape(n, 6), b.reshape(n, 6)
        for i in order:
            r = rhs[i].copy()
            for e in range(scaled.indptr[i], scaled.indptr[i + 1]):
                if scaled.indices[e] != i:
                    r -= scaled.data[e] @ x[scaled.indices[e]]
            x[i] = dinv[i] @ r
        return x.ravel()

    for sweep, order in ((sweeps.forward, sweeps.rows), (sweeps.backward, sweeps.rows[::-1])):
        x = start.copy()
        sweep(x, b)
        expected = gauss_seidel(order)
        assert np.abs(x - expected).max() < 1e-12 * np.abs(expected).max()
    product = scaled @ start
    assert np.abs(sweeps.product(start) - product).max() < 1e-12 * np.abs(product).max()


def test_the_static_solve_on_every_core_gives_the_one_core_solution_and_the_same_bits_twice(tall_model, monkeypatch):
    import sim.step.equilibrium_kernels as kernels
    import sim.runtime as runtime
    from sim.step.equilibrium import StaticSolve
    _on_cpu()
    monkeypatch.setattr(runtime, "CPU_KERNELS_MIN_ELEMENTS", 0)  # a small wall on the kernels all the same
    model, g = tall_model, tall_model.scene.sim.gravity_m_s2
    twice = [StaticSolve(model, g) for _ in range(2)]
    assert np.array_equal(twice[0].u, twice[1].u) and np.array_equal(twice[0].theta, twice[1].theta)
    parallel = StaticSolve(model, g, rtol=1e-9, with_contacts=False).u
    monkeypatch.setattr(kernels, "available", lambda n_elements: False)  # pyamg's sweeps, scipy's product
    serial = StaticSolve(model, g, rtol=1e-9, with_contacts=False).u
    assert np.abs(parallel - serial).max() < 1e-6 * np.abs(serial).max()
    assert not np.array_equal(parallel, serial)  # the two really are different code


def test_the_multigrid_is_pyamgs_on_aggregates_taken_once(tall_model):
    """sim/step/multigrid.py: the first hierarchy is pyamg's smoothed_aggregation_solver with
    AMG_OPTIONS (three levels here), and a later one keeps the aggregates and makes R A P of the
    changed K."""
    import pyamg
    from scipy.sparse import bsr_matrix
    from sim.step.equilibrium import AMG_OPTIONS, COARSE_SOLVER, scaled_system
    from sim.step.multigrid import Multigrid
    model = tall_model
    model._stiffness = None
    scaled, _, _, modes = scaled_system(model, model.scene.sim.gravity_m_s2)
    smoothers = AMG_OPTIONS["presmoother"], AMG_OPTIONS["postsmoother"]
    reference = pyamg.smoothed_aggregation_solver(scaled, B=modes, max_coarse=40, coarse_solver=COARSE_SOLVER,
                                                  **AMG_OPTIONS)
    multigrid = Multigrid(scaled, modes, max_coarse=40)
    ours = multigrid.hierarchy(scaled, *smoothers, COARSE_SOLVER)
    assert len(ours.levels) == len(reference.levels) == 3
    for mine, theirs in zip(ours.levels, reference.levels):
        assert abs(mine.A - theirs.A).max() <= 1e-12 * abs(theirs.A).max()
        if hasattr(theirs, "P"):
            assert abs(mine.P - theirs.P).max() == 0 and abs(mine.R - theirs.R).max() == 0
    b = np.random.default_rng(2).standard_normal(scaled.shape[0])
    x, y = ours.aspreconditioner()(b), reference.aspreconditioner()(b)
    assert np.abs(x - y).max() < 1e-9 * np.abs(y).max()

    changed = bsr_matrix((scaled.data * np.linspace(1.0, 2.0, len(scaled.data))[:, None, None], scaled.indices,
                          scaled.indptr), shape=scaled.shape)
    later = multigrid.hierarchy(changed, *smoothers, COARSE_SOLVER)
    coarse = ours.levels[0].R @ changed @ ours.levels[0].P
    assert abs(later.levels[1].A - coarse).max() <= 1e-12 * abs(coarse).max()
    assert abs(later.levels[1].A - ours.levels[1].A).max() > 1e-3 * abs(coarse).max()  # not the first K's
