"""The wall stands under gravity on its foundation, and breaks into fragments when shot (cpu)."""
import numpy as np
import pytest

from sim import Scene, Shot, Simulation, SimSpec, WallSpec

# a full-height strip of the paper's wall (same height, depth, radius and packing density), so it
# carries the same self-weight per bond in a third of the time
STRIP = dict(size_m=(0.3, 1.0, 0.08), elements=614)


@pytest.fixture(scope="module")
def standing():
    # sleeping off: the settled wall would start asleep and stand trivially; f64 positions: with
    # f32 ones (the default within 2 m of the origin) a ~1 mm/s rounding jitter stays above the
    # settle's rest speed, so it settles its full time and its early end (tested here) never comes
    sim = Simulation.from_scene(Scene(wall=WallSpec(**STRIP), sim=SimSpec(frame_rate_hz=20.0, sleep=False,
                                                                         position_precision="f64")), arch="cpu")
    for _ in range(8):  # 0.4 s
        sim.step_frame()
    return sim


def test_wall_stands_without_shots(standing):
    s = standing.summary()
    assert s["bonds_broken"] == 0 and s["anchors_broken"] == 0
    assert s["fragments"] == [standing.model.n_elements]
    snap = standing.state.to_numpy()
    sag = np.abs(snap["elem_pos"] - standing.model.elem_pos0).max()
    assert sag < 2e-3  # m: settles by about a millimetre under its own weight
    assert s["max_speed_m_s"] < 0.05


def test_the_settle_ends_once_every_element_is_slower_than_its_rest_speed(standing):
    """From the static solution the strip is at rest (every element slower than
    wall.settle_rest_speed_m_s) long before its 0.05 s of settling: the settle stops there (and the
    weakest bonds still survive it: test_weak_bonds_survive_the_walls_own_weight_after_settling)."""
    from sim.step.settle import SETTLE_CHECK_STEPS, at_rest
    full = round(standing.scene.wall.settle_s / standing.dt)
    steps = standing.summary()["settle_steps"]
    assert steps % SETTLE_CHECK_STEPS == 0 and 0 < steps < full
    v = np.linalg.norm(standing.state.elem_vel.to_numpy(), axis=1).max()
    r = standing.model.elem_radius
    assert v > 0 and not at_rest(standing.state, r, 0.5 * v) and at_rest(standing.state, r, 2.0 * v + 1.0)


@pytest.mark.slow
def test_wall_breaks_into_fragments_when_shot():
    shots = [Shot(time_s=0.0, position_m=(0.0, 0.6, 0.2), velocity_m_s=(0.0, 0.0, -15.0), radius_m=0.08)]
    sim = Simulation.from_scene(Scene(wall=WallSpec(**STRIP), shots=shots, sim=SimSpec(frame_rate_hz=20.0)),
                                arch="cpu")
    for _ in range(4):  # 0.2 s
        sim.step_frame()
    s = sim.summary()
    assert s["balls_launched"] == 1
    assert s["bonds_broken"] > 0.05 * s["bonds"]
    assert s["fragment_count"] > 10
    assert sum(s["broken_by"].values()) == s["bonds_broken"]
    assert s["broken_by"]["stretch"] > 0
    assert sum(s["fragments"]) == s["elements"]
    # the ball went through or stuck in the wall: it lost speed
    assert np.linalg.norm(sim.state.to_numpy()["ball_vel"][0]) < 15.0


@pytest.mark.parametrize("settle_s, expect_breaks", [(0.05, False), (0.0, True)])
def test_weak_bonds_survive_the_walls_own_weight_after_settling(settle_s, expect_breaks):
    """p_i = 0.001 (the paper's weakest level): after settling, breaking is measured from the loaded
    wall, so nothing breaks without a hit; measured from the unloaded packing, gravity alone snaps them."""
    from sim import FractureSpec
    # sleeping off: a settled wall starts asleep, which would hide a wall that is not at rest
    scene = Scene(wall=WallSpec(**STRIP, settle_s=settle_s), fracture=FractureSpec(uniform_strength=0.001),
                  sim=SimSpec(frame_rate_hz=20.0, sleep=False))
    sim = Simulation.from_scene(scene, arch="cpu")
    for _ in range(3):  # 0.15 s
        sim.step_frame()
    broken = sim.summary()["bonds_broken"]
    assert (broken > 50) if expect_breaks else (broken == 0), broken
