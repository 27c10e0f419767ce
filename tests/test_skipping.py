"""Skipping work a scene does not need changes nothing it should not: the serial frame-per-launch
loop gives the parallel loop's result to rounding, and shared between two threads its own result
bit for bit; neighbour lists rebuilt lazily give the result
of rebuilding every step (to float rounding) and are rebuilt far less often; a settled wall
sleeps, a ball wakes only the elements it disturbs, and sleeping leaves an impact's outcome within
tolerance of the run without it."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest
from conftest import ROOT, SCENES

from sim import Simulation, load_scene

TINY = SCENES / "tiny_wall.toml"
# an elastic impact: nothing breaks, so runs can be compared element by element
ELASTIC = ["material.bond_break_strain=1e9", "material.bond_break_bend_rad=1e9", "material.bond_break_twist_rad=1e9",
           "wall.anchor_strength=1e9", "shots[0].velocity_m_s=[0, 0, -3]", "sim.frame_rate_hz=200"]


def run(overrides, frames=4, scene=TINY):
    sim = Simulation.from_scene(load_scene(scene, overrides), arch="cpu")
    for _ in range(frames):
        sim.step_frame()
    return sim


def test_serial_loop_matches_the_parallel_loop():
    # the two loops are compiled separately (LLVM may contract or reorder float operations
    # differently), so they agree to rounding, not bit for bit; each is deterministic by itself
    a = run(ELASTIC + ["sim.step_loop=\"serial\"", "sim.precision=\"f64\""])
    b = run(ELASTIC + ["sim.step_loop=\"parallel\"", "sim.precision=\"f64\""])
    assert a.solver.serial and not b.solver.serial
    sa, sb = a.state.to_numpy(), b.state.to_numpy()
    r = a.model.elem_radius
    moved = np.abs(sa["elem_pos"] - a.initial_pos).max()
    assert moved > 1e-3 * r  # the ball did push the wall: a real comparison
    assert np.abs(sa["elem_pos"] - sb["elem_pos"]).max() < 1e-6 * r
    assert np.abs(sa["ball_vel"] - sb["ball_vel"]).max() < 1e-9


def test_lazy_neighbour_lists_match_rebuilding_every_step():
    lazy = run(ELASTIC + ["sim.neighbour_skin_radii=0.5", "sim.precision=\"f64\""])
    every = run(ELASTIC + ["sim.neighbour_skin_radii=0.0", "sim.precision=\"f64\""])
    steps = lazy.state.steps
    assert every.solver.grid.builds[None] >= steps  # every step (and the first force evaluation)
    assert lazy.solver.grid.builds[None] < 0.2 * steps
    r = lazy.model.elem_radius
    err = np.abs(lazy.state.elem_pos.to_numpy() - every.state.elem_pos.to_numpy()).max()
    assert err < 1e-6 * r  # f64: only the order of the force sums differs
    ball = np.abs(lazy.state.ball_pos.to_numpy()[0] - every.state.ball_pos.to_numpy()[0]).max()
    assert ball < 1e-9


def test_bodies_beyond_the_play_region_change_when_lists_are_made_never_a_force():
    """A ball fired from 2.5 m away (outside the play region until it comes within 1 m) still hits
    the wall, and a second one flying away outside it (40 m/s) stops the lists being remade: the same state
    as with no region to rounding (a missed contact would differ by its impulse), with far fewer list
    builds. Not bit for bit: lists remade at other times hold other non-touching neighbours, which
    shifts where the touching ones sit in the list, and the compiler's fast-math code may split a
    contact sum by list position (on an AMD EPYC host one element's torque differed by 1 ulp after
    3443 steps: 2e-16 m in the positions after 9 frames, 6e-14 of the velocities)."""
    shots = ELASTIC[:4] + ["shots=[{time_s=0, position_m=[0, 0.15, 2.5], velocity_m_s=[0, 0, -20], radius_m=0.06},"
                           " {time_s=0, position_m=[1.5, 0.6, 0], velocity_m_s=[40, 0, 0], radius_m=0.05}]",
                           "sim.precision=\"f64\""]
    region = run(shots, frames=9)
    none = run(shots + ["sim.play_margin_m=1e6"], frames=9)
    a, b = region.state.to_numpy(), none.state.to_numpy()
    assert a["ball_vel"][0][2] > -15.0  # the far shot reached the wall and was slowed by it
    assert np.abs(a["elem_pos"] - region.initial_pos).max() > 1e-3 * region.model.elem_radius
    for name in ("elem_pos", "elem_vel", "elem_quat", "elem_omega", "ball_pos", "ball_vel"):
        assert np.abs(a[name] - b[name]).max() <= 1e-9 * np.abs(b[name]).max(), name
    builds, builds_none = region.solver.grid.builds[None], none.solver.grid.builds[None]
    assert builds_none > 300 and builds < 0.5 * builds_none, (builds, builds_none)  # the ball flying off at 40 m/s


def test_a_ball_flying_past_a_still_wall_remakes_the_lists_once_per_skin():
    """An element and a ball close in by at most the sum of their moves: past a wall at rest, a ball
    flies a whole skin between list remakes (twice as far as the elements' half skin)."""
    past = ["wall.settle_s=0.01", "shots[0].position_m=[-0.5, 0.15, 0.5]", "shots[0].velocity_m_s=[20, 0, 0]"]
    sim = Simulation.from_scene(load_scene(TINY, past), arch="cpu")
    builds0 = sim.solver.grid.builds[None]
    start = sim.state.ball_pos.to_numpy()[0].copy()
    for _ in range(3):
        sim.step_frame()
    assert sim.state.elem_awake.to_numpy().sum() == 0  # the wall never stirred
    flown = np.linalg.norm(sim.state.ball_pos.to_numpy()[0] - start)
    skin = sim.scene.sim.neighbour_skin_radii * sim.model.elem_radius
    builds = sim.solver.grid.builds[None] - builds0
    assert flown / skin - 1 <= builds <= flown / skin + 1, (builds, flown / skin)


def test_settled_wall_sleeps_and_a_ball_wakes_only_what_it_disturbs():
    # a wall 3x as wide as the tiny one, the ball on its left end
    wide = ["wall.size_m=[0.9, 0.3, 0.08]", "wall.elements=360", "wall.settle_s=0.01",
            "shots[0].position_m=[-0.35, 0.15, 0.2]", "shots[0].time_s=0.005", "sim.frame_rate_hz=500"]
    sim = Simulation.from_scene(load_scene(TINY, wide), arch="cpu")
    assert sim.state.elem_awake.to_numpy().sum() == 0  # settled = at rest = asleep
    for _ in range(5):  # 10 ms: the ball, launched at 5 ms, arrives at 11.7 ms
        sim.step_frame()
    assert sim.state.elem_awake.to_numpy().sum() == 0
    sim.step_frame()  # 12 ms: just hit; the disturbance crosses the 0.9 m wall in ~6 ms
    awake = sim.state.elem_awake.to_numpy().astype(bool)
    x = sim.state.elem_pos.to_numpy()[:, 0]
    assert awake[x < -0.3].mean() > 0.9  # around the impact
    assert awake[x > 0.3].mean() < 0.1   # the far end has not been disturbed yet
    moved = np.abs(sim.state.elem_pos.to_numpy() - sim.initial_pos).max(axis=1)
    assert moved[~awake].max() == 0.0  # a sleeping element does not move at all


@pytest.mark.slow
def test_sleeping_keeps_an_impact_within_tolerance():
    slow = ["wall.settle_s=0.01"]
    on = run(ELASTIC + slow + ["sim.sleep=true"], frames=8)
    off = run(ELASTIC + slow + ["sim.sleep=false"], frames=8)
    r = on.model.elem_radius
    diff = np.linalg.norm(on.state.elem_pos.to_numpy() - off.state.elem_pos.to_numpy(), axis=1)
    assert np.sqrt(np.mean(diff ** 2)) < 0.01 * r  # RMS under 1 % of a radius
    vb_on, vb_off = on.state.ball_vel.to_numpy()[0], off.state.ball_vel.to_numpy()[0]
    assert np.abs(vb_on - vb_off).max() < 0.01 * np.abs(vb_off).max()


def test_a_sleeping_element_wakes_when_its_bond_breaks():
    sim = Simulation.from_scene(load_scene(TINY, ["wall.settle_s=0.01", "shots[0].time_s=1e9"]), arch="cpu")
    st, pairs = sim.state, sim.model.bond_pairs
    assert st.elem_awake.to_numpy().sum() == 0
    mine = np.flatnonzero((pairs == 0).any(axis=1))  # element 0's bonds, made to break at any strain
    strength = np.ones(sim.model.n_bonds)
    strength[mine] = 0.0
    sim.control.set_strengths(strength)  # straight into the field: no notify_changed, nothing wakes
    st.elem_awake[0] = 1
    st.elem_vel[0] = [0.0, 0.0, 0.5 * sim.scene.sim.sleep_speed_m_s]  # too slow to wake anything itself
    sim.step(2)
    intact = st.bond_intact.to_numpy()[: sim.model.n_bonds].astype(bool)
    assert not intact[mine].any() and intact.sum() == sim.model.n_bonds - len(mine)
    partners = set(pairs[mine].ravel()) - {0}
    awake = st.elem_awake.to_numpy().astype(bool)
    assert set(np.flatnonzero(awake)) == partners | {0}


def test_a_loaded_bond_wakes_its_sleeping_end():
    """A sleeper is held fixed: a bond pulled past sim.sleep_wake_load of its breaking threshold by
    its awake end wakes it (so slow creep cannot snap bonds against it); nothing else wakes."""
    woken = {}
    for load in (0.25, 1.0):
        # a low breaking strain and a high wake speed: the nudge below is about half the threshold, yet
        # the speed it gives element 0 (< 1 cm/s mid-step) is too low to wake its neighbours by itself
        sim = Simulation.from_scene(load_scene(TINY, ["wall.settle_s=0.01", "shots[0].time_s=1e9",
                                                      "material.bond_break_strain=6e-4", "sim.sleep_speed_m_s=0.02",
                                                      f"sim.sleep_wake_load={load}"]), arch="cpu")
        st, pairs = sim.state, sim.model.bond_pairs
        st.elem_awake[0] = 1
        st.elem_pos[0] = (st.elem_pos.to_numpy()[0] + [1e-5, 0.0, 0.0]).tolist()  # strain <= 3e-4: half the threshold
        sim.step(1)
        assert st.bond_intact.to_numpy()[: sim.model.n_bonds].all()
        partners = set(pairs[(pairs == 0).any(axis=1)].ravel()) - {0}
        awake = set(np.flatnonzero(st.elem_awake.to_numpy()))
        assert awake - partners <= {0}
        woken[load] = awake & partners
    assert len(woken[0.25]) >= 1 and len(woken[1.0]) == 0


@pytest.mark.slow
def test_compaction_drops_broken_bonds_and_changes_nothing():
    # the tiny wall breaks under its ball: compacting the bond list must leave the same result
    # (the same intact bonds, visited in the same order), with the broken bonds out of the loop
    breaking = ["sim.precision=\"f64\"", "sim.sleep=false"]
    on = run(breaking + ["sim.bond_compaction=0.05"], frames=6)
    off = run(breaking + ["sim.bond_compaction=0"], frames=6)
    intact = on.state.bond_intact.to_numpy()[:on.model.n_bonds].astype(bool)
    assert (~intact).sum() > 0.1 * len(intact)  # a real break-up
    assert on.solver.scratch.bond_compactions[None] >= 2 and off.solver.scratch.bond_compactions[None] == 0
    loop = on.solver.scratch.bond_active.to_numpy()[:on.solver.scratch.n_active_bonds[None]]
    assert np.all(np.diff(loop) > 0)  # in index order
    assert set(np.flatnonzero(intact)) <= set(loop)  # every intact bond is still visited
    assert len(loop) - intact.sum() <= 0.05 * len(loop) + 1  # and at most the threshold of broken ones
    assert off.solver.scratch.n_active_bonds[None] == off.model.n_bonds
    # each element's run of bond ends holds the ends of exactly the bonds still in the loop
    sc, first = on.solver.scratch, on.model_fields.adj_offset.to_numpy()
    count, ends = sc.end_count.to_numpy(), sc.end_bond.to_numpy()
    pairs = on.model.bond_pairs
    for i in range(on.model.n_elements):
        mine = np.flatnonzero((pairs == i).any(axis=1))
        assert sorted(ends[first[i]:first[i] + count[i]]) == sorted(set(mine) & set(loop))
    slots = sc.end_slot.to_numpy()[loop]
    assert np.array_equal(ends[slots[:, 0]], loop) and np.array_equal(ends[slots[:, 1]], loop)
    assert np.array_equal(intact, off.state.bond_intact.to_numpy()[:off.model.n_bonds].astype(bool))
    r = on.model.elem_radius
    assert np.abs(on.state.elem_pos.to_numpy() - off.state.elem_pos.to_numpy()).max() < 1e-9 * r


# the tiny wall hit hard enough to break bonds, sleeping and waking included, every loop shared
# (no minimum wall size), then a ball fired into the broken wall: two launches of frames
OVERRIDES = ["sim.frame_loop_min_elements=0", "shots[0].velocity_m_s=[0, 0, -40]", "sim.frame_rate_hz=200"]
SCRIPT = r"""
import json, sys
import numpy as np
from sim import Simulation, load_scene
from sim.runtime import init_taichi


def run(scene, overrides):
    sim = Simulation.from_scene(load_scene(scene, overrides), arch="cpu")
    for _ in range(6):
        sim.step_frame()
    sim.fire([0.05, 0.1, 0.2], [0.0, 0.0, -20.0], radius_m=0.04)
    for _ in range(4):
        sim.step_frame()
    s = sim.summary()
    return {"threads": s["frame_loop_threads"], "loop": s["step_loop"], "broken": s["bonds_broken"],
            "asleep": s["elements_asleep"], "steps": sim.state.steps,
            "state": {k: np.ascontiguousarray(v).tobytes().hex() for k, v in sim.state.to_numpy().items()}}


if __name__ == "__main__":
    init_taichi("cpu")
    out = run(sys.argv[1], json.loads(sys.argv[2]))
    # the same wall under the default frame_loop_min_elements (256): one thread
    small = Simulation.from_scene(load_scene(sys.argv[1]), arch="cpu")
    out["small_wall_threads"] = small.summary()["frame_loop_threads"]
    print(json.dumps(out))
"""


@pytest.mark.parametrize("lanes", ["0", "1"])
def test_two_threads_give_the_one_thread_state_bit_for_bit(lanes, monkeypatch):
    """The serial loop's frame shared between two threads: the one-thread state bit for bit (every
    loop index writes only its own outputs, the spin barriers order the loops as the parallel
    kernel's task boundaries do), with the bond loop one by one and 8 bonds at a time. Two threads
    in a subprocess (the suite runs the frame loop on one thread per process, conftest.py), one
    thread here."""
    monkeypatch.setenv("SHATTERBOX_BOND_LANES", lanes)
    env = dict(os.environ, SHATTERBOX_CPU_THREADS="2", SHATTERBOX_FRAME_LOOP_THREADS="2", PYTHONPATH=str(ROOT))
    scene = str(TINY)
    proc = subprocess.run([sys.executable, "-c", SCRIPT, scene, json.dumps(OVERRIDES + ["sim.frame_loop_threads=2"])],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    two = json.loads(proc.stdout.strip().splitlines()[-1])
    namespace = {}
    exec(compile(SCRIPT, "frame_threads_script", "exec"), namespace)  # run() without its __main__ part
    one = namespace["run"](scene, OVERRIDES + ["sim.frame_loop_threads=1"])
    assert (one["loop"], one["threads"]) == ("serial", 1)
    assert (two["loop"], two["threads"]) == ("serial", 2)
    assert one["broken"] > 0 and one["steps"] == two["steps"]  # a real break-up, the same steps
    differing = [k for k in one["state"] if one["state"][k] != two["state"][k]]
    assert not differing, f"state arrays that differ between one and two threads: {differing}"
    assert (one["broken"], one["asleep"]) == (two["broken"], two["asleep"])
    assert two["small_wall_threads"] == 1  # below sim.frame_loop_min_elements a barrier costs more than it splits
