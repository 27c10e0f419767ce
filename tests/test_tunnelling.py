"""No tunnelling (sim/build/travel.py): a fast ball is sub-stepped or refused, never let through.

Before the travel rule a 1e5 m/s ball crossed the wall in one step with no bond broken and exit 0."""
from pathlib import Path

import pytest

from sim import Simulation
from sim.build.model import build_model
from sim.scene import SceneError
from sim.scene.spec import Scene, Shot, SimSpec, WallSpec

RADIUS = 0.017


def small_wall(speed_m_s, frame_rate_hz=2000.0, **sim):
    """A 0.4 m wall of 330 elements with one 0.08 m steel ball launched 3 cm in front of it."""
    return Scene(wall=WallSpec(size_m=(0.4, 0.4, 0.08), elements=330, element_radius_m=RADIUS),
                 shots=[Shot(time_s=0.0, position_m=(0.0, 0.2, 0.15), velocity_m_s=(0.0, 0.0, -speed_m_s), radius_m=0.08)],
                 sim=SimSpec(frame_rate_hz=frame_rate_hz, **sim), name="tunnel")


def momentum(sim, a):
    return (sim.model.elem_mass[:, None] * a["elem_vel"]).sum(0) + \
        (a["ball_mass"][:, None] * a["ball_vel"] * a["ball_active"][:, None]).sum(0)


def test_a_1e3_m_s_ball_is_sub_stepped_and_smashes_through_conserving_momentum():
    sim = Simulation.from_scene(small_wall(1e3), arch="cpu")
    bound = sim.model.stable_dt_estimate()
    # elements it strikes leave at up to 2 x 1e3 m/s: within 0.25 r per step
    assert sim.dt <= 0.25 * RADIUS / 2e3 * (1 + 1e-9)
    assert sim.dt < bound / 10  # the stability bound alone would have stepped 17x longer
    sim.step(1)
    p0 = momentum(sim, sim.arrays())
    for _ in range(2):  # 1 ms: the ball crosses the 8 cm wall
        sim.step_frame()
    a, summary = sim.arrays(), sim.summary()
    assert summary["bonds_broken"] > 300  # it breaks its way through (it broke none when it tunnelled)
    assert a["ball_pos"][0, 2] < -0.1  # and is out the back
    ball_momentum_lost = sim.arrays()["ball_mass"][0] * (1e3 - abs(a["ball_vel"][0, 2]))
    assert ball_momentum_lost > 100.0  # kg m/s handed to the elements (16.7 kg ball)
    # z momentum is conserved through the hit: gravity, floor and anchors act along y or slowly
    assert momentum(sim, a)[2] == pytest.approx(p0[2], rel=1e-4)


def test_a_1e5_m_s_ball_is_refused_with_what_to_change():
    with pytest.raises(SceneError) as err:
        build_model(small_wall(1e5, frame_rate_hz=60.0), with_cells=False)
    message = str(err.value)
    assert err.value.key == "shots[0].velocity_m_s"
    assert "tunnel" in message and "sim.max_steps_per_frame" in message
    # the fastest speed it offers is one the rule takes: 0.25 r x 60 Hz x 20000 steps / 2
    assert "lower the speed to at most 2550 m/s" in message


def test_a_requested_step_too_long_for_the_ball_is_refused():
    with pytest.raises(SceneError) as err:
        Simulation.from_scene(small_wall(1e3, dt_s=1e-5), arch="cpu")
    assert err.value.key == "sim.dt_s"
    assert "sim.dt_s <= 2.12e-06 s" in str(err.value)


def test_the_default_speeds_keep_the_stability_step():
    model = build_model(small_wall(15.0), with_cells=False)
    assert model.scene.sim.dt_s == pytest.approx(model.stable_dt_estimate(), rel=1e-12)


def test_firing_faster_than_the_built_step_allows_is_refused():
    sim = Simulation.from_scene(small_wall(15.0), arch="cpu")
    with pytest.raises(SceneError, match="fire at most"):
        sim.fire([0.0, 0.2, 0.5], [0.0, 0.0, -1e3])
    assert sim.control.shots_used == 1  # nothing was launched
    assert sim.fire([0.0, 0.2, 0.5], [0.0, 0.0, -20.0]) >= 0


def test_cli_refuses_1e5_m_s_with_exit_code_2(tmp_path, capsys):
    from app.commands.cli import main
    scene_file = str(Path(__file__).resolve().parents[1] / "scenes" / "default.toml")
    code = main(["run", scene_file, "--frames", "1", "--quiet",
                 "--set", "shots[0].velocity_m_s=[0,0,-1e5]"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert err[-1].startswith(f"shatterbox: error: {scene_file}: shots[0].velocity_m_s: ")
    assert "Traceback" not in "\n".join(err)
