"""The engine's shape: workspaces reuse compiled kernels, States are interchangeable, and the
scene is never written at run time (sim/step/workspace.py, state.py, control.py)."""
import math
import os
import subprocess
import sys

import numpy as np
import pytest
from conftest import ROOT, SCENES, cpu_only

from sim import Simulation, load_scene
from sim.runtime import QUICK_COMPILE_ENV
from sim.step.workspace import POOL, bond_capacity


def make(arch, overrides=()):
    return Simulation.from_scene(load_scene(SCENES / "two_bonded.toml", list(overrides)), arch=arch, precision="f64")


def period(sim, frames=400):
    """Mean period of the bond's axial oscillation from its upward zero crossings, s."""
    stretch, times = [], []
    for _ in range(frames):
        sim.step_frame()
        p = sim.state.elem_pos.to_numpy()
        stretch.append(np.linalg.norm(p[1] - p[0]) - 0.04)
        times.append(sim.time_s)
    s, t = np.array(stretch), np.array(times)
    up = np.flatnonzero((s[:-1] < 0) & (s[1:] >= 0))
    return np.diff(t[up] - s[up] * (t[up + 1] - t[up]) / (s[up + 1] - s[up])).mean()


@cpu_only
def test_second_simulation_reuses_kernels_with_its_own_constants(arch):
    """Another stiffness is a run-time value: no new workspace (no compilation), and the period
    follows the new stiffness (2 pi sqrt(m / 2k))."""
    first = make(arch)
    del first
    made = POOL.made
    stiff = make(arch, ["material.bond_stiffness_n_m=4e5"])
    assert POOL.made == made
    m = stiff.scene.material.density_kg_m3 * 4.0 / 3.0 * math.pi * 0.017 ** 3
    assert period(stiff) == pytest.approx(2 * math.pi * math.sqrt(m / (2 * 4e5)), rel=1e-4)


@cpu_only
def test_live_simulations_never_share_fields(arch):
    """Two simulations alive at once get their own workspaces: stepping one leaves the other."""
    a, b = make(arch), make(arch)
    assert a.state is not b.state
    before = b.state.elem_pos.to_numpy()
    for _ in range(5):
        a.step_frame()
    np.testing.assert_array_equal(b.state.elem_pos.to_numpy(), before)
    a_state = a.state
    a.close()
    c = make(arch)  # takes the workspace a gave back, fresh
    assert c.state is a_state and c.time_s == 0.0


@cpu_only
def test_saved_state_replays_bit_for_bit(arch):
    """save() / load() restore everything a step reads: stepping on from a loaded state repeats
    the same trajectory exactly."""
    sim = make(arch)
    for _ in range(20):
        sim.step_frame()
    saved = sim.state.save()
    for _ in range(30):
        sim.step_frame()
    end = sim.state.to_numpy()
    sim.state.load(saved)
    sim.notify_changed("all")
    for _ in range(30):
        sim.step_frame()
    again = sim.state.to_numpy()
    for key in ("elem_pos", "elem_vel", "elem_quat", "elem_omega"):
        np.testing.assert_array_equal(again[key], end[key], err_msg=key)
    assert again["time_s"] == end["time_s"]


@cpu_only
def test_the_suites_quick_compile_steps_as_the_optimised_kernels(arch, tmp_path):
    """The suite compiles CPU kernels without Taichi's advanced optimisations
    (SHATTERBOX_QUICK_COMPILE, tests/conftest.py); users' runs compile with them. A ball breaking
    the tiny wall for a frame (its impact: ~290 bonds broken) in a process with the optimised
    kernels gives what the suite's kernels give here (the same arithmetic in another order, so to
    rounding, not to the bit: a few bonds on the edge may go the other way). One frame, because a
    break-up grows rounding: an element freed by one such bond flies off on another path, and by
    the fourth frame the two compiles of the scalar bond loop broke 346 and 320 bonds (2026-12-25,
    a Zen 2 host; 291 and 292 after the first). Without sleeping: the optimised step kernel
    compiled in 12.5 s without its code against 20.7 s with it (one cold run each, 2026-12-18)."""
    assert os.environ.get(QUICK_COMPILE_ENV) == "1"
    frames, scene, overrides = 1, SCENES / "tiny_wall.toml", ["sim.sleep=false"]
    code = ("import sys, numpy as np; from sim import Simulation, load_scene; "
            "sim = Simulation.from_scene(load_scene(sys.argv[1], sys.argv[3:]), arch='cpu'); "
            f"[sim.step_frame() for _ in range({frames})]; s = sim.state.to_numpy(); "
            "np.savez(sys.argv[2], elem_pos=s['elem_pos'], bond_intact=s['bond_intact'])")
    run = subprocess.run([sys.executable, "-c", code, str(scene), str(tmp_path / "optimised.npz"), *overrides], cwd=ROOT,
                         env={**os.environ, QUICK_COMPILE_ENV: "0"}, capture_output=True, text=True,
                         timeout=600)
    assert run.returncode == 0, run.stderr[-2000:]
    optimised = np.load(tmp_path / "optimised.npz")
    sim = Simulation.from_scene(load_scene(scene, overrides), arch=arch)
    for _ in range(frames):
        sim.step_frame()
    quick = sim.state.to_numpy()
    broken = (~quick["bond_intact"]).sum()
    assert broken > 50  # the impact is under way
    assert abs(int((~optimised["bond_intact"]).sum()) - int(broken)) <= 0.05 * broken
    moved = np.linalg.norm(quick["elem_pos"] - sim.initial_pos, axis=1).max()
    apart = np.linalg.norm(optimised["elem_pos"] - quick["elem_pos"], axis=1)
    assert moved > 0.01
    # the two compiles round differently (fused multiply-adds where the other has none): after the
    # first frame 1 of 291 broken bonds differs, every element ends within 5 % of the largest move
    # (0.12 m) of the other compile's, the median 0.03 % (2026-12-25, the scalar bond loop)
    assert np.mean(apart < 0.05 * moved) >= 0.95
    assert np.median(apart) < 0.01 * moved


@cpu_only
def test_a_reset_run_repeats_the_first_run_bit_for_bit(arch):
    """reset() goes back to exactly the state a new simulation starts from (settled wall, asleep,
    fresh neighbour lists), so the shots break the wall the same way, to the last bit; and a second
    simulation of the scene on the first one's workspace (with debris on before) does too."""
    scene = load_scene(SCENES / "tiny_wall.toml")
    def run(sim):
        for _ in range(12):
            sim.step_frame()
        return sim.state.to_numpy(), sim.summary()["neighbour_list_builds"]
    sim = Simulation.from_scene(scene, arch=arch)
    sim.enable_debris(True)
    first, builds = run(sim)
    sim.reset()
    again, builds_again = run(sim)
    sim_state = sim.state
    sim.close()
    second = Simulation.from_scene(load_scene(SCENES / "tiny_wall.toml"), arch=arch)
    assert second.state is sim_state  # the same workspace, and nothing of the first run's debris in it
    assert not second.control.debris_feed_on and second.state.elem_contact_peak.to_numpy().max() == 0.0
    fresh, _ = run(second)
    assert (~first["bond_intact"]).sum() > 0 and builds_again == builds  # the shot broke bonds
    for other in (again, fresh):
        for key in ("elem_pos", "elem_vel", "bond_intact", "ball_pos"):
            np.testing.assert_array_equal(other[key], first[key], err_msg=key)


@cpu_only
def test_regroup_and_debris_leave_the_scene_alone(arch):
    scene = load_scene(SCENES / "tiny_wall.toml")
    sim = Simulation.from_scene(scene, arch=arch)
    before = (scene.fracture, scene.debris.enabled)
    sim.regroup(n=2.0)
    sim.enable_debris(not scene.debris.enabled)
    assert (scene.fracture, scene.debris.enabled) == before
    assert sim.fracture_settings.n == 2.0 and sim.debris_enabled != before[1]


@cpu_only
def test_notify_changed_names_what_it_accepts(arch):
    with pytest.raises(ValueError, match="positions"):
        make(arch).notify_changed("colour")


@pytest.mark.parametrize("n", [0, 1, 63, 64, 65, 1000, 13_000, 13_107, 1_000_000])
def test_bond_capacity_holds_every_bond_with_little_to_spare(n):
    cap = bond_capacity(n)
    assert cap >= max(n, 1) and (n <= 64 or cap <= 1.125 * n + 1)
    assert bond_capacity(cap) == cap  # a capacity is its own capacity: sizes come in steps


def test_the_serial_loop_is_refused_off_the_cpu(arch):
    """A GPU backend ends a long serial loop early (Vulkan ran 120 of 2000 steps): the serial loop
    is a CPU loop, asked for elsewhere it is a scene error; auto picks the parallel loop there."""
    from conftest import precision_for
    from sim.scene import SceneError
    scene = load_scene(SCENES / "two_bonded.toml", ['sim.step_loop="serial"'])
    if arch == "cpu":
        assert Simulation.from_scene(scene, arch=arch, precision="f64").solver.serial
        return
    with pytest.raises(SceneError, match="sim.step_loop"):
        Simulation.from_scene(scene, arch=arch, precision=precision_for(arch))
    auto = Simulation.from_scene(load_scene(SCENES / "two_bonded.toml"), arch=arch, precision=precision_for(arch))
    assert not auto.solver.serial


def test_a_ball_fired_from_inside_the_wall_starts_clear_of_it():
    """A ball fired from inside the wall (a click on a heap of pieces, debris in front of the wall)
    starts moved back along its flight until it overlaps nothing, and the hit runs without blowing
    up (placed inside, it flung elements out at 216 m/s within two frames). With no flight to move
    back along, the fire is refused with a clear error."""
    from sim.scene.spec import SceneError
    sim = Simulation.from_scene(load_scene(SCENES / "tiny_wall.toml"), arch="cpu")
    sim.step_frame()
    pos = sim.state.elem_pos.to_numpy().astype(np.float64)
    aim = pos[len(pos) // 2] + np.array([0.0, 0.0, 0.01])
    radius = 0.08
    slot = sim.fire(aim, (0.0, 0.0, -15.0), radius_m=radius, density_kg_m3=7800.0)
    start = sim.state.ball_pos.to_numpy()[slot].astype(np.float64)
    assert np.allclose(start[:2], aim[:2]) and start[2] > aim[2]  # moved back along its flight (+z)
    assert np.linalg.norm(pos - start, axis=1).min() >= radius + sim.model.elem_radius
    r = sim.model.elem_radius
    assert start[2] <= pos[:, 2].max() + r + radius + r + 1e-9  # just clear of the wall's face (steps of r)
    second = sim.fire(aim, (0.0, 0.0, -15.0), radius_m=radius, density_kg_m3=7800.0)  # the same click again
    assert second != slot
    assert np.linalg.norm(sim.state.ball_pos.to_numpy()[second] - start) >= 2 * radius  # clear of the first ball
    for _ in range(10):
        sim.step_frame()
        sim.check_health()
    assert sim.summary()["bonds_broken"] > 0  # it hit the wall
    with pytest.raises(SceneError, match="would start inside"):
        sim.fire(sim.state.elem_pos.to_numpy()[0], (0.0, 0.0, 0.0), radius_m=radius)
