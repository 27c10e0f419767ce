"""Numerical stability: unstable time steps are refused with the bound in the message, a run that
diverges anyway stops with a diagnosis and keeps its outputs, and stress cases stay finite."""
import json
import subprocess
import sys

import numpy as np
import pytest
from conftest import ROOT, SCENES

from sim import Simulation, load_scene
from sim.scene import SceneError
from sim.simulation import SimulationDiverged

TINY = SCENES / "tiny_wall.toml"


def test_an_unstable_time_step_is_refused_with_the_bound():
    scene = load_scene(TINY, ["sim.dt_s=2e-4"])
    from sim.build.model import build_model
    bound = build_model(scene, with_cells=False).stable_dt_estimate()
    with pytest.raises(SceneError, match=r"sim\.dt_s.*stability bound") as err:
        Simulation.from_scene(scene)
    assert f"{bound:.4g}" in str(err.value)


def test_cli_refuses_an_unstable_step_with_exit_2(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "app", "run", str(TINY), "--set", "sim.dt_s=2e-4", "--quiet"],
                          cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "sim.dt_s" in proc.stderr and "stability bound" in proc.stderr


def test_a_diverging_run_stops_with_a_diagnosis_and_keeps_its_outputs(tmp_path):
    summary = tmp_path / "s.json"
    proc = subprocess.run([sys.executable, "-m", "app", "run", str(TINY), "--frames", "20", "--quiet",
                           "--set", "sim.dt_s=1e-3", "--set", "sim.allow_unstable_dt=true",
                           "--summary", str(summary)], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1
    assert "blew up" in proc.stderr and "element" in proc.stderr and "stability bound" in proc.stderr
    s = json.loads(summary.read_text())
    assert s["completed"] is False and s["frames"] < 5  # caught in the first frames


def test_check_health_names_the_element():
    sim = Simulation.from_scene(load_scene(TINY))
    sim.check_health()
    pos = sim.state.elem_pos.to_numpy()
    pos[7] = np.nan
    sim.state.elem_pos.from_numpy(pos)
    with pytest.raises(SimulationDiverged, match=r"element 7 ") as err:
        sim.check_health()
    assert list(err.value.where["element"]) == [7]
    pos[7] = 0.0
    sim.state.elem_pos.from_numpy(pos)
    vel = sim.state.elem_vel.to_numpy()
    vel[3] = [0.0, 0.0, 2.0 * sim.speed_limit_m_s()]
    sim.state.elem_vel.from_numpy(vel)
    with pytest.raises(SimulationDiverged, match=r"element 3 moves at") as err:
        sim.check_health()
    # the tiny wall's 0.06 m steel ball at 15 m/s: 794 J, which its lightest element (0.144 kg) would
    # carry at 105 m/s, more than 3 x 15
    ball = 7800.0 * 4.0 / 3.0 * np.pi * 0.06 ** 3
    pinched = (2 * 0.5 * ball * 15.0 ** 2 / sim.model.elem_mass.min()) ** 0.5
    assert pinched > 3 * 15.0
    assert sim.speed_limit_m_s() == pytest.approx(pinched + (2 * 9.81 * 10) ** 0.5 + 1, rel=1e-3)


@pytest.mark.parametrize("sets", [[], ["wall.settle_s=0.02", "shots=[]"]], ids=["packed", "settled"])
def test_the_start_speed_scale_is_taken_late_from_the_start(sets):
    """The start's elastic energy in the lightest element, taken from the start's pose when first
    needed (13 s of host work at 10^6 elements): the same value as from the state at t = 0, and
    check_health stops the same speeds with it."""
    sim = Simulation.from_scene(load_scene(TINY, sets))
    e = sim.energies()  # the state at t = 0
    expected = (2.0 * (e["bond_j"] + e["contact_j"]) / sim.model.elem_mass.min()) ** 0.5
    assert sim._initial_speed_scale_m_s is None  # not taken at the start
    assert sim.initial_speed_scale_m_s == expected
    if sets:  # no ball: the settled wall's load sets the limit, above the limit without it
        low, high = sim.speed_limit_m_s(with_start=False), sim.speed_limit_m_s()
        assert high > low + 0.3
        sim._initial_speed_scale_m_s = None
        vel = sim.state.elem_vel.to_numpy()
        vel[3] = [0.0, 0.0, 0.5 * (low + high)]
        sim.state.elem_vel.from_numpy(vel)
        sim.check_health()  # above the limit without the start, below the limit with it
        vel[3] = [0.0, 0.0, high + 0.1]
        sim.state.elem_vel.from_numpy(vel)
        with pytest.raises(SimulationDiverged, match=r"element 3 moves at"):
            sim.check_health()


def test_an_element_pinched_between_a_ball_and_the_floor_is_no_blow_up(tmp_path):
    """A lone element on the floor under a falling 0.08 m steel ball at 15 m/s is squeezed out at
    ~78 m/s, 5x the ball's speed, at any time step: the soft contacts' physics, not a divergence
    (the app stopped on it, as 3 x the ball's speed was the limit). check_health lets it pass: the
    ball's kinetic energy bounds what an element can be given."""
    speeds = {}
    for dt in (4.3e-5, 1e-5):
        scene = tmp_path / f"pinch_{dt}.toml"
        scene.write_text(f"""
[elements]
positions_m = [[0.0, 0.017, 0.0], [0.3, 0.017, 0.0]]
radius_m = 0.017
[sim]
frames = 12
dt_s = {dt}
[[shots]]
position_m = [0.005, 0.3, 0.0]
velocity_m_s = [0.0, -15.0, 0.0]
radius_m = 0.08
""")
        sim = Simulation.from_scene(load_scene(scene), arch="cpu")
        fastest = 0.0
        for _ in range(12):
            sim.step_frame()
            sim.check_health()
            fastest = max(fastest, float(np.linalg.norm(sim.state.elem_vel.to_numpy(), axis=1).max()))
        speeds[dt] = fastest
    assert speeds[4.3e-5] > 4.0 * 15.0  # really pinched: past the old limit of 3 x 15 + a fall
    assert speeds[4.3e-5] == pytest.approx(speeds[1e-5], rel=0.02)  # the same at a quarter of the step


@pytest.mark.parametrize("overrides", [
    ["shots[0].velocity_m_s=[0, 0, -200]", "sim.dt_s=0"],                     # a very fast ball (sub-stepped)
    ["shots[0].velocity_m_s=[0, 0, -1]"],                                     # a slow one
    ["shots[0].density_kg_m3=1e6", "shots[0].velocity_m_s=[0, 0, -30]"],      # a very heavy one
    ["fracture.strategy=\"uniform\"", "fracture.uniform_strength=1e-6"],       # all brittle
    ["fracture.strategy=\"uniform\"", "fracture.uniform_strength=1e6"],        # all hard
], ids=["200m/s", "1m/s", "heavy", "all-brittle", "all-hard"])
def test_stress_cases_stay_finite(overrides):
    sim = Simulation.from_scene(load_scene(TINY, overrides))
    for _ in range(12):
        sim.step_frame()
        sim.check_health()
    s = sim.summary()
    assert np.isfinite(s["energy_j"]["total_j"]) and s["max_speed_m_s"] < 1e3


def test_stiffness_x100_at_its_own_bound_stays_finite():
    scene = load_scene(TINY, ["material.bond_stiffness_n_m=1e8", "material.contact_stiffness_n_m=1e8"])
    from sim.build.model import build_model
    bound = build_model(scene, with_cells=False).stable_dt_estimate()
    scene = load_scene(TINY, ["material.bond_stiffness_n_m=1e8", "material.contact_stiffness_n_m=1e8",
                              f"sim.dt_s={0.9 * bound!r}", "sim.frame_rate_hz=600"])
    sim = Simulation.from_scene(scene)
    for _ in range(6):
        sim.step_frame()
        sim.check_health()


def test_initial_overlaps_push_apart_without_blowing_up():
    # two spheres overlapping by 30 % of the radius, no damping: the contact spring's energy
    # becomes kinetic energy and nothing more
    scene = load_scene(SCENES / "two_colliding.toml", [
        "elements.positions_m=[[-0.01445, 0, 0], [0.01445, 0, 0]]", "elements.velocities_m_s=[[0, 0, 0], [0, 0, 0]]",
        "material.contact_damping_normal_n_s_m=0.0", "material.contact_damping_tangential_n_s_m=0.0"])
    sim = Simulation.from_scene(scene, precision="f64")
    e0 = sim.energies()["total_j"]
    overlap = 2 * 0.017 - 2 * 0.01445
    assert e0 == pytest.approx(0.5 * scene.material.contact_stiffness_n_m * overlap ** 2, rel=1e-9)
    for _ in range(20):
        sim.step_frame()
        sim.check_health()
    e = sim.energies()
    assert e["contact_j"] == 0.0 and e["kinetic_j"] == pytest.approx(e0, rel=1e-3)


def test_energy_error_stays_bounded_over_a_long_run():
    """A bonded pair oscillating with no damping for 10^4 steps (10 periods, omega dt = 0.0064):
    velocity Verlet's energy error oscillates at the (omega dt)^2 level and does not drift, so
    the second half of the run is no worse than the first. (bench/stability.py runs a 120-element
    wall for 10^5 steps; each step here is mostly the ~0.7 ms of kernel dispatch.)"""
    sim = Simulation.from_scene(load_scene(SCENES / "two_bonded.toml"), precision="f64")
    e0 = sim.energies()["total_j"]
    errors = []
    for _ in range(100):  # 100 steps apart (a period is ~987): every phase is sampled
        sim.step(100)
        errors.append(abs(sim.energies()["total_j"] - e0) / e0)
    assert sim.state.steps == 10_000
    assert max(errors) < 3e-5
    assert max(errors[50:]) < 1.2 * max(errors[:50])


def test_a_neighbour_list_overflow_stops_the_run_with_a_diagnosis():
    """60 spheres of r = 0.017 m crammed into 2 cm: each has 59 others within 2 r + skin, 11 more than
    its list holds, so contacts would be missed; check_health says so instead of carrying on."""
    from sim import scene_from_dict
    pos = np.random.default_rng(0).uniform(-0.01, 0.01, (60, 3)) + [0.0, 1.0, 0.0]
    scene = scene_from_dict({"elements": {"positions_m": pos.tolist()}, "floor": {"enabled": False},
                             "sim": {"dt_s": 1e-7, "frame_rate_hz": 1e6, "allow_unstable_dt": True}})
    sim = Simulation.from_scene(scene, arch="cpu")
    sim.step(1)
    with pytest.raises(SimulationDiverged, match=r"contacts were missed: overflowed the neighbour list by 11 "
                                                 r"\(capacity 48 elements within 2 r \+ skin of an element: elements overlap deeply"):
        sim.check_health()


def _teschner_bucket(cell, n_buckets):
    """sim.step.forces.hash_cell in numpy (i32 products wrap as the kernel's do)."""
    c = np.asarray(cell, dtype=np.int32)
    with np.errstate(over="ignore"):
        h = (c[0] * np.int32(73856093)) ^ (c[1] * np.int32(19349663)) ^ (c[2] * np.int32(83492791))
    return int(h & (n_buckets - 1))


def test_three_full_cells_in_one_grid_bucket_do_not_overflow_it():
    """A heap of pieces fills cells of the hashed grid with up to 8 centres each, and a bucket may
    take several cells: the default wall laid flat filled one to 18-22 (sim/step/neighbours.py),
    and 16 overflowed in the app. Three cells of 8 (cubes of side 2.05 r, no overlaps) that hash to
    one bucket: every element still finds its 6 neighbours and the run goes on."""
    from sim import scene_from_dict
    r = 0.017
    cell = 3.0 * r   # the grid's cell: 2 r + the default skin of 1 r
    n_buckets = 64   # 24 elements: the table's smallest size
    first = (0, 30, 0)
    cells = [first]
    for c in ((x, y, z) for x in range(0, 80, 3) for y in range(30, 60, 3) for z in range(0, 80, 3)):
        if len(cells) < 3 and c != first and _teschner_bucket(c, n_buckets) == _teschner_bucket(first, n_buckets):
            cells.append(c)
    corners = 0.25 * r + 2.05 * r * np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)])
    pos = np.concatenate([np.asarray(c) * cell + corners for c in cells])
    scene = scene_from_dict({"elements": {"positions_m": pos.tolist(), "radius_m": r}, "floor": {"enabled": False},
                             "sim": {"dt_s": 1e-6, "frame_rate_hz": 1e5, "gravity_m_s2": [0.0, 0.0, 0.0]}})
    sim = Simulation.from_scene(scene, arch="cpu")
    sim.step(1)
    grid = sim.solver.grid
    assert len(cells) == 3 and grid.n_buckets == n_buckets
    sim.check_health()  # no overflow (at a capacity of 16: "overflowed the grid bucket by 8")
    # each corner's 3 edges (2.05 r) and 3 face diagonals (2.9 r) are within 3 r; the body diagonal is not
    assert (grid.nbr_count.to_numpy() == 6).all()


def _leapfrog_growth(stiffness, damping, h):
    """Largest |eigenvalue| of one step of velocity Verlet with the dashpots fed the half-step
    velocity (as the kernels do), unit masses: (x_n, v_{n-1/2}) -> (x_{n+1}, v_{n+1/2})."""
    eye = np.eye(len(stiffness))
    kick = eye - h * damping
    step = np.block([[eye - h * h * stiffness, h * kick], [-h * stiffness, kick]])
    return np.abs(np.linalg.eigvals(step)).max()


def test_the_tight_bounds_condition_keeps_a_damped_system_stable():
    """sim.build.stability's tighter bound rests on: Verlet is stable while (h/2) C + (h^2/4) K < 1
    (mass-weighted, largest eigenvalue). Random stiffness and damping matrices that do not commute
    (the dashpots and springs of different shapes): stable at the largest such h, and that h is
    longer than the one from adding the two largest eigenvalues (Weyl)."""
    rng = np.random.default_rng(3)
    gained = 0
    for _ in range(200):
        n = int(rng.integers(2, 8))
        a = rng.standard_normal((n, n)) * rng.uniform(0.1, 3.0)
        b = rng.standard_normal((n, int(rng.integers(1, n + 1)))) * rng.uniform(0.0, 3.0)
        stiffness, damping = a @ a.T, b @ b.T

        def largest_h(lam):
            lo, hi = 1e-6, 100.0
            for _ in range(60):
                mid = np.sqrt(lo * hi)
                lo, hi = (mid, hi) if lam(mid) < 1.0 else (lo, mid)
            return lo

        tight = largest_h(lambda h: np.linalg.eigvalsh(0.5 * h * damping + 0.25 * h * h * stiffness).max())
        k_max, c_max = np.linalg.eigvalsh(stiffness).max(), np.linalg.eigvalsh(damping).max()
        weyl = largest_h(lambda h: 0.5 * h * c_max + 0.25 * h * h * k_max)
        assert _leapfrog_growth(stiffness, damping, tight) <= 1.0 + 1e-9
        assert tight >= weyl * (1.0 - 1e-9)
        gained += tight > 1.01 * weyl
    assert gained > 100  # it is tighter for most of them


def test_the_paper_walls_bound_is_tighter_than_weyls():
    """The paper wall's bound (the tight one) is longer than Weyl's: its spin modes, which set the
    step, no longer take the contacts' normal dashpots (bench/stability.py measures both against
    the largest stable step)."""
    from sim import Scene
    from sim.build.model import build_model
    from sim.build import stability as st
    model = build_model(Scene(), with_cells=False)
    weyl, tight = st.weyl_stable_dt(model), model.stable_dt_estimate()
    assert 1.04 * weyl < tight < 1.3 * weyl
