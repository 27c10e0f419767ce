"""Physics against analytic answers and conservation laws, on every backend (`arch` fixture)."""
import math

import numpy as np
import pytest
from conftest import SCENES, precision_for, tol, cpu_only

from sim import Simulation, load_scene
from sim.measure.energy import bond_angles_np


def make_sim(scene, arch):
    return Simulation.from_scene(scene, arch=arch, precision=precision_for(arch))


def relative_speed(scene):
    v = np.asarray(scene.elements.velocities_m_s)
    return float(np.linalg.norm(v[1] - v[0]))


def elem_mass(scene):
    return scene.material.density_kg_m3 * 4.0 / 3.0 * math.pi * scene.elements.radius_m ** 3


def test_free_fall(arch):
    scene = load_scene(SCENES / "falling_sphere.toml")
    sim = make_sim(scene, arch)
    for _ in range(50):
        sim.step_frame()
    t = sim.time_s
    y = sim.state.to_numpy()["elem_pos"][0, 1]
    assert t == pytest.approx(0.5, rel=1e-6)
    # velocity Verlet is exact for constant acceleration: only round-off remains
    assert y == pytest.approx(2.0 - 0.5 * 9.81 * t * t, abs=tol(arch, 1e-10, 2e-5))
    vy = sim.state.to_numpy()["elem_vel"][0, 1]
    assert vy == pytest.approx(-9.81 * t, rel=tol(arch, 1e-10, 1e-5))


@pytest.mark.slow
@cpu_only
def test_local_damping_spares_free_fall_and_damps_a_bond(arch):
    """Cundall's local damping acts on the bond and contact forces, not on the weight: free fall is
    still exact, and an undamped bond's oscillation (its dashpot is 0) decays: each cycle takes
    about 4 alpha of its energy, so its amplitude falls to ~(1 - 2 alpha) per cycle."""
    alpha = 0.1
    scene = load_scene(SCENES / "falling_sphere.toml", [f"material.local_damping={alpha}"])
    sim = make_sim(scene, arch)
    for _ in range(50):
        sim.step_frame()
    t = sim.time_s
    assert sim.state.to_numpy()["elem_vel"][0, 1] == pytest.approx(-9.81 * t, rel=1e-9)
    scene = load_scene(SCENES / "two_bonded.toml", [f"material.local_damping={alpha}"])
    sim = make_sim(scene, arch)
    stretch = []
    for _ in range(240):  # 2.4 periods of ~99 frames
        sim.step_frame()
        p = sim.state.elem_pos.to_numpy()
        stretch.append(np.linalg.norm(p[1] - p[0]) - 0.04)
    stretch = np.abs(np.array(stretch))
    first, later = stretch[:60].max(), stretch[180:].max()
    assert later < 0.8 * first   # damped (undamped, the test_bond_axial_oscillation_period bond keeps its amplitude)


@pytest.mark.slow
def test_bond_axial_oscillation_period(arch):
    scene = load_scene(SCENES / "two_bonded.toml")
    sim = make_sim(scene, arch)
    rest = 0.04
    stretch, times = [], []
    for _ in range(1200):  # about 5 periods at 10 steps per frame
        sim.step_frame()
        p = sim.state.elem_pos.to_numpy()  # one field, not the whole snapshot: this runs 1200 times
        stretch.append(np.linalg.norm(p[1] - p[0]) - rest)
        times.append(sim.time_s)
    stretch, times = np.array(stretch), np.array(times)
    up = np.flatnonzero((stretch[:-1] < 0) & (stretch[1:] >= 0))  # upward zero crossings
    crossings = times[up] - stretch[up] * (times[up + 1] - times[up]) / (stretch[up + 1] - stretch[up])
    measured = np.diff(crossings).mean()
    m, k = elem_mass(scene), scene.material.bond_stiffness_n_m
    expected = 2 * math.pi * math.sqrt(m / (2 * k))  # two equal masses: reduced mass m/2
    assert len(crossings) >= 4
    assert measured == pytest.approx(expected, rel=tol(arch, 1e-4, 2e-3))
    amplitude = relative_speed(scene) / math.sqrt(2 * k / m)
    assert np.abs(stretch).max() == pytest.approx(amplitude, rel=tol(arch, 1e-3, 1e-2))


@cpu_only
@pytest.mark.parametrize("strength", [1.0, 0.5])
def test_bond_breaks_at_stretch_threshold_times_strength(arch, strength):
    """Peak strain = relative speed / (omega L0); a threshold 1% below it breaks, 1% above does not."""
    results = {}
    for margin in (0.99, 1.01):
        scene = load_scene(SCENES / "two_bonded.toml")
        m, k = elem_mass(scene), scene.material.bond_stiffness_n_m
        peak_strain = relative_speed(scene) / math.sqrt(2 * k / m) / 0.04
        scene.material.bond_break_strain = margin * peak_strain / strength
        scene.bonds.strength = (strength,)
        sim = make_sim(scene, arch)
        for _ in range(60):  # past the first peak (a quarter period is ~55 frames)
            sim.step_frame()
        snap = sim.state.to_numpy()
        results[margin] = (snap["bond_intact"][0], snap["bond_broken_by"][0])
    assert results[0.99] == (False, 1)  # broken by stretch
    assert results[1.01] == (True, 0)


STEPS = 1500  # 1.5 ms: past the first angle peak of both the bend and the twist mode


def _spin_scene(axis):
    scene = load_scene(SCENES / "two_bonded.toml")
    scene.elements.velocities_m_s = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    scene.elements.angular_velocities_rad_s = (tuple(30.0 * np.asarray(axis, dtype=float)), (0.0, 0.0, 0.0))
    return scene


@cpu_only
@pytest.mark.parametrize("criterion, axis, code", [("bend", (0, 0, 1), 2), ("twist", (1, 0, 0), 3)])
def test_bond_breaks_at_angle_threshold(arch, criterion, axis, code):
    """Spin one element (perpendicular to the bond: bend; about it: twist). The largest angle of an
    unbreakable run, computed independently from the trajectory, is the breaking point."""
    scene = _spin_scene(axis)
    sim = make_sim(scene, arch)
    peak = 0.0
    pairs, attach = sim.model.bond_pairs, sim.model.bond_attach
    for _ in range(STEPS):
        sim.step(1)
        bend, twist = bond_angles_np(sim.state.elem_pos.to_numpy(), sim.state.elem_quat.to_numpy(), pairs, attach)
        peak = max(peak, float(bend[0] if criterion == "bend" else abs(twist[0])))
    assert peak > 1e-3
    for margin, expect_intact in ((0.99, False), (1.01, True)):
        scene = _spin_scene(axis)
        setattr(scene.material, f"bond_break_{criterion}_rad", margin * peak / 0.5)
        scene.bonds.strength = (0.5,)
        sim = make_sim(scene, arch)
        sim.step(STEPS)
        snap = sim.state.to_numpy()
        assert snap["bond_intact"][0] == expect_intact, (criterion, margin, peak)
        assert snap["bond_broken_by"][0] == (0 if expect_intact else code)


def test_contact_restitution_matches_spring_dashpot(arch):
    scene = load_scene(SCENES / "two_colliding.toml")
    sim = make_sim(scene, arch)
    for _ in range(40):  # 4 ms: contact lasts ~0.8 ms
        sim.step_frame()
    v = sim.state.to_numpy()["elem_vel"]
    e_measured = (v[1, 0] - v[0, 0]) / 1.0
    m_eff = elem_mass(scene) / 2
    k, eta = scene.material.contact_stiffness_n_m, scene.material.contact_damping_normal_n_s_m
    zeta = eta / (2 * math.sqrt(m_eff * k))
    e_expected = math.exp(-zeta * math.pi / math.sqrt(1 - zeta * zeta))
    assert 0.3 < e_expected < 0.8  # the scene really tests damping
    assert e_measured == pytest.approx(e_expected, rel=tol(arch, 2e-3, 5e-3))
    assert np.abs(v[:, 1:]).max() < 1e-9  # head-on: nothing sideways


def _small_wall(shot_speed, damping=True, breakable=True, gravity=False):
    from sim import Scene, Shot, SimSpec, WallSpec, FloorSpec
    scene = Scene(wall=WallSpec(size_m=(0.24, 0.24, 0.08), elements=96, anchor_height_m=0.0, settle_s=0.0),
                  floor=FloorSpec(enabled=False),
                  # no sleeping: a sleeper is a fixed boundary until woken, so momentum and energy are
                  # conserved exactly only without it (its error is measured in bench/skipping.py)
                  sim=SimSpec(frames=30, gravity_m_s2=(0.0, -9.81 if gravity else 0.0, 0.0), seed=3, sleep=False),
                  shots=[Shot(time_s=0.0, position_m=(0.03, 0.15, 0.14), velocity_m_s=(0.0, 0.0, -shot_speed),
                              radius_m=0.05)])
    if not damping:
        for name in ("contact_damping_normal_n_s_m", "contact_damping_tangential_n_s_m", "bond_damping_n_s_m"):
            setattr(scene.material, name, 0.0)
    if not breakable:
        scene.material.bond_break_strain = 10.0
        scene.material.bond_break_bend_rad = 10.0
        scene.material.bond_break_twist_rad = 10.0
    return scene


def _momenta(snap, model):
    m = model.elem_mass[:, None]
    act = snap["ball_active"]
    bm = snap["ball_mass"][act][:, None]
    p = (m * snap["elem_vel"]).sum(0) + (bm * snap["ball_vel"][act]).sum(0)
    inertia = model.elem_inertia[:, None]
    L = (np.cross(snap["elem_pos"], m * snap["elem_vel"]) + inertia * snap["elem_omega"]).sum(0)
    bi = 0.4 * bm * snap["ball_radius"][act][:, None] ** 2
    L += (np.cross(snap["ball_pos"][act], bm * snap["ball_vel"][act]) + bi * snap["ball_omega"][act]).sum(0)
    return p, L


@pytest.mark.slow
def test_momentum_conserved_in_breaking_impact(arch):
    scene = _small_wall(shot_speed=12.0)
    sim = make_sim(scene, arch)
    sim.step(1)
    p0, L0 = _momenta(sim.state.to_numpy(), sim.model)
    for _ in range(20):
        sim.step_frame()
    snap = sim.state.to_numpy()
    p1, L1 = _momenta(snap, sim.model)
    assert (~snap["bond_intact"]).sum() > 10  # the impact really broke the wall
    scale = np.linalg.norm(p0)
    assert np.linalg.norm(p1 - p0) / scale < tol(arch, 1e-9, 1e-4)
    lever = scale * 0.3  # momentum x a length of the scene
    # f64 conserves it to rounding; f32 (vulkan) drifts by ~1e-4 of it over these 8000 steps
    # (0.94-1.01e-4 measured with neighbour-list skins of 0, 0.5 and 1 r): float rounding, not physics
    assert np.linalg.norm(L1 - L0) / lever < tol(arch, 1e-9, 3e-4)


@pytest.mark.slow
def test_energy_conserved_without_damping(arch):
    scene = _small_wall(shot_speed=2.0, damping=False, breakable=False)
    sim = make_sim(scene, arch)
    sim.step(1)
    e0 = sim.energies()["total_j"]
    energies = []
    for _ in range(30):
        sim.step_frame()
        energies.append(sim.energies())
    totals = np.array([e["total_j"] for e in energies])
    assert max(e["bond_j"] + e["contact_j"] for e in energies) > 0.02 * e0  # energy really went into springs
    # Verlet's energy oscillates (bounded, no drift) by ~(omega dt)^2 of the fastest excited mode:
    # 2.6e-4 at this wall's automatic step (75 us), 1.1e-4 at 61 us; a missing or doubled force
    # term drifts by percent
    assert np.abs(totals - e0).max() / e0 < tol(arch, 4e-4, 2e-3)


@cpu_only
def test_same_seed_same_result(arch):
    runs = []
    for _ in range(2):
        sim = make_sim(_small_wall(shot_speed=12.0), arch)
        for _ in range(5):
            sim.step_frame()
        runs.append(sim.state.to_numpy())
    for key in ("elem_pos", "elem_vel", "elem_quat", "bond_intact", "ball_pos"):
        np.testing.assert_array_equal(runs[0][key], runs[1][key], err_msg=key)


def test_floor_restitution_of_a_dropped_element(arch):
    """An element hitting the floor rebounds with the spring-dashpot restitution of the floor contact."""
    scene = load_scene(SCENES / "falling_sphere.toml")
    scene.floor.enabled = True
    scene.elements.positions_m = ((0.0, 0.0175, 0.0),)
    scene.elements.velocities_m_s = ((0.0, -1.0, 0.0),)
    scene.sim.gravity_m_s2 = (0.0, 0.0, 0.0)
    scene.sim.dt_s, scene.sim.frame_rate_hz = 1e-6, 1e4
    sim = make_sim(scene, arch)
    for _ in range(30):  # 3 ms; the contact lasts ~0.4 ms
        sim.step_frame()
    v = sim.state.to_numpy()["elem_vel"][0]
    m, k, eta = elem_mass(scene), scene.floor.stiffness_n_m, scene.floor.damping_normal_n_s_m
    zeta = eta / (2 * math.sqrt(m * k))
    expected = math.exp(-zeta * math.pi / math.sqrt(1 - zeta * zeta))
    assert 0.2 < expected < 0.9
    assert v[1] == pytest.approx(expected, rel=tol(arch, 2e-3, 5e-3))


@pytest.mark.slow
def test_ball_rests_on_the_floor_at_static_equilibrium(arch):
    """A ball (a single large element) settles where the floor spring carries its weight."""
    from sim import Scene, Shot, SimSpec, ElementsSpec
    shot = Shot(time_s=0.0, position_m=(0.0, 0.1, 0.0), velocity_m_s=(0.0, 0.0, 0.0), radius_m=0.1)
    scene = Scene(elements=ElementsSpec(positions_m=((5.0, 0.5, 0.0),)), shots=[shot],
                  sim=SimSpec(dt_s=4e-5, frame_rate_hz=10.0, max_balls=1))
    # settle quickly; the step bound counts this dashpot on the light element too (c dt / m < 2)
    scene.floor.damping_normal_n_s_m = 2000.0
    sim = make_sim(scene, arch)
    for _ in range(4):  # 0.4 s: twelve decay times of the damped bounce (zeta omega = 31 / s)
        sim.step_frame()
    mass = 7800.0 * 4.0 / 3.0 * math.pi * 0.1 ** 3
    expected = 0.1 - mass * 9.81 / scene.floor.stiffness_n_m
    snap = sim.state.to_numpy()
    assert snap["ball_active"][0]
    assert snap["ball_pos"][0, 1] == pytest.approx(expected, abs=tol(arch, 1e-6, 1e-5))
    assert abs(snap["ball_vel"][0, 1]) < 1e-3


def test_sliding_sphere_rolls_at_five_sevenths(arch):
    """Coulomb friction on the floor: a sphere launched sliding ends rolling at 5/7 of its speed,
    after 2 v0 / (7 mu g), whatever mu is (solid sphere, I = 2/5 m r^2)."""
    scene = load_scene(SCENES / "falling_sphere.toml")
    scene.floor.enabled = True
    scene.floor.damping_tangential_n_s_m = 1000.0  # far above mu |F_n| / v: always capped while sliding
    scene.floor.damping_normal_n_s_m = 50.0
    m, r = elem_mass(scene), scene.elements.radius_m
    scene.elements.positions_m = ((0.0, r - m * 9.81 / scene.floor.stiffness_n_m, 0.0),)
    scene.elements.velocities_m_s = ((1.0, 0.0, 0.0),)
    scene.sim.dt_s, scene.sim.frame_rate_hz = 2e-5, 100.0
    sim = make_sim(scene, arch)
    mu, g = scene.floor.friction_coefficient, 9.81
    t_roll = 2 * 1.0 / (7 * mu * g)
    sim.step(round(0.5 * t_roll / sim.dt))
    v_half = sim.state.to_numpy()["elem_vel"][0, 0]
    assert v_half == pytest.approx(1.0 - mu * g * 0.5 * t_roll, rel=tol(arch, 5e-3, 1e-2))  # decelerating at mu g
    sim.step(round(1.0 * t_roll / sim.dt))
    snap = sim.state.to_numpy()
    assert snap["elem_vel"][0, 0] == pytest.approx(5.0 / 7.0, rel=tol(arch, 3e-3, 1e-2))
    assert snap["elem_omega"][0, 2] == pytest.approx(-snap["elem_vel"][0, 0] / r, rel=tol(arch, 5e-3, 1e-2))


@cpu_only
def test_fire_launches_a_ball_now_from_a_free_slot(arch):
    """Interactive shots: `fire` takes the next free slot, launches at the current time and flies."""
    scene = load_scene(SCENES / "falling_sphere.toml")
    scene.sim.gravity_m_s2 = (0.0, 0.0, 0.0)
    scene.sim.max_balls = 2
    sim = make_sim(scene, arch)
    sim.step(10)
    t_fire = sim.time_s
    assert sim.fire((0.0, 5.0, 1.0), (0.0, 0.0, -2.0), radius_m=0.05) == 0
    sim.step(100)
    snap = sim.state.to_numpy()
    assert snap["ball_active"][0] and not snap["ball_active"][1]
    assert snap["ball_pos"][0, 2] == pytest.approx(1.0 - 2.0 * (sim.time_s - t_fire), abs=tol(arch, 1e-9, 1e-5))
    assert sim.fire((0, 5, 1), (0, 0, -2)) == 1 and sim.fire((0, 5, 1), (0, 0, -2)) == -1  # slots used up



def test_positions_are_f64_on_the_cpu_only_for_walls_reaching_past_two_metres():
    """Within 2 m of the origin an f32 position is rounded to 1.2e-7 m, where walls come to rest;
    f64 positions there would only cost the step 4-5 %."""
    import taichi as ti
    kinds = {}
    for where in ("[[0.0, 1.0, 0.5]]", "[[0.0, 7.0, 0.0]]"):
        scene = load_scene(SCENES / "falling_sphere.toml", ['sim.precision="f32"', f"elements.positions_m={where}"])
        sim = Simulation.from_scene(scene, arch="cpu")
        kinds[where] = (sim.state.position_type, sim.state.elem_pos.to_numpy().dtype, sim.solver.structure.f64_positions)
        sim.close()
    assert kinds["[[0.0, 1.0, 0.5]]"] == (ti.f32, np.float32, False)
    assert kinds["[[0.0, 7.0, 0.0]]"] == (ti.f64, np.float64, True)
    scene = load_scene(SCENES / "falling_sphere.toml", ['sim.precision="f32"', "elements.positions_m=[[0.0, 1.0, 0.5]]",
                                                        'sim.position_precision="f64"'])
    with Simulation.from_scene(scene, arch="cpu") as sim:  # asked for
        assert sim.state.position_type == ti.f64


def test_a_slow_element_far_from_the_origin_moves_by_every_step():
    """Positions of a wall reaching past 2 m are f64 on the CPU in f32 runs too: at 7 m from the origin one f32 step of a
    position is 4.8e-7 m, and a drift of h v = 1e-7 m per step would round to nothing (the element
    would never move; in a wall, the stiff bonds turned such rounding into a jitter that kept tall
    walls from ever resting). Here 1000 steps of h v <= 1e-7 m move it by their sum."""
    scene = load_scene(SCENES / "falling_sphere.toml", ['sim.precision="f32"', "sim.gravity_m_s2=[0.0, 0.0, 0.0]",
                                                        "elements.positions_m=[[7.0, 7.0, 0.0]]",
                                                        "elements.velocities_m_s=[[9e-5, 0.0, 0.0]]", "sim.sleep=false"])
    sim = Simulation.from_scene(scene, arch="cpu")
    assert sim.dt * 9e-5 < 1e-7
    sim.step(1000)
    x = sim.state.elem_pos.to_numpy()[0]
    assert x[0] - 7.0 == pytest.approx(1000 * sim.dt * 9e-5, rel=1e-6)  # each step's h v in f32
    assert x[1] == 7.0
    sim.close()
