"""The bond loop eight bonds at a time (sim.step.bond_lanes) gives the one-by-one loop's step: from
one state, mid break-up, one step of each moves every element the same to f32 rounding and breaks
the same bonds."""
import numpy as np
import pytest
from conftest import SCENES

from sim import Simulation, load_scene

# the tiny wall hit hard: its bonds break within a few frames, some elements asleep at the back
BREAKING = ["shots[0].velocity_m_s=[0, 0, -40]", "sim.frame_rate_hz=200"]


def simulation(monkeypatch, lanes: bool):
    monkeypatch.setenv("SHATTERBOX_BOND_LANES", "1" if lanes else "0")
    sim = Simulation.from_scene(load_scene(SCENES / "tiny_wall.toml", BREAKING), arch="cpu")
    assert sim.solver.serial and sim.solver.lanes_on == lanes
    return sim


@pytest.mark.parametrize("frames", [1, 3])
def test_eight_lanes_step_as_the_scalar_loop(monkeypatch, frames):
    lanes, scalar = simulation(monkeypatch, True), simulation(monkeypatch, False)
    for _ in range(frames):
        lanes.step_frame()
    saved = lanes.state.save()
    n = lanes.model.n_bonds
    before = lanes.state.bond_intact.to_numpy()[:n].astype(bool)
    if frames > 1:
        assert (~before).sum() > 0.05 * n and n % 8 != 0  # mid break-up; the last group part empty
    scalar.state.load(saved)
    scalar.notify_changed("all")
    lanes.state.load(saved)
    lanes.notify_changed("all")
    steps = 20
    lanes.step(steps)
    scalar.step(steps)
    a, b = lanes.state.to_numpy(), scalar.state.to_numpy()
    r = lanes.model.elem_radius
    moved = np.abs(a["elem_pos"] - saved["elem_pos"]).max()
    assert moved > 1e-3 * r  # the wall moves: a real comparison
    assert np.abs(a["elem_pos"] - b["elem_pos"]).max() < 1e-6 * r
    speed = np.abs(b["elem_vel"]).max()
    assert np.abs(a["elem_vel"] - b["elem_vel"]).max() < 1e-4 * speed
    assert np.abs(a["elem_omega"] - b["elem_omega"]).max() < 1e-4 * np.abs(b["elem_omega"]).max()
    intact_a, intact_b = a["bond_intact"][:n].astype(bool), b["bond_intact"][:n].astype(bool)
    assert np.array_equal(intact_a, intact_b)
    assert np.array_equal(a["bond_broken_by"][:n], b["bond_broken_by"][:n])
    if frames > 1:
        assert (before & ~intact_a).sum() > 0  # bonds broke in these steps, in both the same
