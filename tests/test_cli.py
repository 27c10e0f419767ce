"""The `shatterbox` command line, run as a subprocess: help, bad input (exit 2), and one short real run.

Every subprocess pays Taichi's start-up; the real run (64 elements, 2 frames) is shared by several
tests through module-scoped fixtures.
"""
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT

RUN_FLAGS = ["--frames", "--arch", "--precision", "--set", "--summary", "--state", "--trajectory", "--quiet"]

SMALL = """\
name = "small"

[wall]
size_m = [0.2, 0.2, 0.08]
elements = 64
element_radius_m = 0.017

[sim]
frames = 2
frame_rate_hz = 60.0
precision = "f64"   # the command line's --precision f32 must win

[[shots]]
time_s = 0.0
position_m = [0.0, 0.1, 0.2]
velocity_m_s = [0.0, 0.0, -15.0]
radius_m = 0.08
"""
FRAMES = 2
# the default time step is automatic: the wall's stability bound, rounded down to whole steps per frame
N_BALL_SLOTS = 16  # sim.max_balls default


def shatterbox(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "app", *map(str, args)], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout)


def script():
    path = Path(sys.executable).parent / "shatterbox"
    if not path.exists():
        pytest.skip("the shatterbox console script is not installed next to this Python")
    return str(path)


def assert_bad_input(proc, *fragments):
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stdout
    for fragment in fragments:
        assert fragment in proc.stderr, f"{fragment!r} not in {proc.stderr!r}"
    assert '"elements"' not in proc.stdout  # no summary was printed


# --- help -----------------------------------------------------------------------------------------

def test_help():
    proc = subprocess.run([script(), "--help"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "usage: shatterbox" in proc.stdout
    assert "run" in proc.stdout
    assert "Traceback" not in proc.stderr


def test_run_help_mentions_every_flag():
    proc = subprocess.run([script(), "run", "--help"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "usage: shatterbox run" in proc.stdout
    assert "scene" in proc.stdout
    for flag in RUN_FLAGS:
        assert flag in proc.stdout, flag
    for choice in ("cpu", "vulkan", "f32", "f64"):
        assert choice in proc.stdout


def test_no_command_is_bad_input():
    proc = shatterbox()
    assert proc.returncode == 2
    assert "usage: shatterbox" in proc.stderr


# --- bad input ------------------------------------------------------------------------------------

def test_bad_scene_exits_2_naming_file_and_key(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(SMALL.replace("[sim]", "[material]\nbond_break_strain = -0.01\n\n[sim]"))
    proc = shatterbox("run", path, "--quiet")
    assert_bad_input(proc, "shatterbox: error:", f"{path}: material.bond_break_strain:", "must be > 0.0")


@pytest.mark.parametrize("override, fragments", [
    ("sim.bogus=1", ["{path}: sim.bogus: unknown key"]),
    ("shots[4].time_s=1", ["--set: shots[4].time_s:", "there is no shot 4 (the scene has 1)"]),
])
def test_bad_override_exits_2(tmp_path, override, fragments):
    path = tmp_path / "small.toml"
    path.write_text(SMALL)
    proc = shatterbox("run", path, "--set", override, "--quiet")
    assert_bad_input(proc, "shatterbox: error:", *[f.format(path=path) for f in fragments])


@pytest.mark.parametrize("variable", ["SHATTERBOX_CPU_THREADS", "SHATTERBOX_FRAME_LOOP_THREADS"])
def test_a_bad_thread_count_in_the_environment_exits_2(tmp_path, variable, monkeypatch):
    path = tmp_path / "small.toml"
    path.write_text(SMALL)
    monkeypatch.setenv(variable, "two")
    proc = shatterbox("run", path, "--quiet")
    assert_bad_input(proc, f"environment: {variable}: 'two' is not a whole number of threads >= 1")


def test_missing_file_exits_2(tmp_path):
    path = tmp_path / "missing.toml"
    proc = shatterbox("run", path, "--quiet")
    assert_bad_input(proc, f"{path}: file not found")


def test_negative_frames_exits_2(tmp_path):
    path = tmp_path / "small.toml"
    path.write_text(SMALL)
    proc = shatterbox("run", path, "--frames", "-1", "--quiet")
    assert_bad_input(proc, "--frames", "-1", "must be >= 0")


@pytest.mark.parametrize("flag, value, message", [("--arch", "tpu", "invalid choice: 'tpu'"),
                                                  ("--frames", "x", "invalid int value: 'x'")])
def test_bad_flag_value_exits_2(tmp_path, flag, value, message):
    path = tmp_path / "small.toml"
    path.write_text(SMALL)
    proc = shatterbox("run", path, flag, value)
    assert_bad_input(proc, flag, message)


def test_non_numeric_shot_index_exits_2(tmp_path):
    path = tmp_path / "small.toml"
    path.write_text(SMALL)
    proc = shatterbox("run", path, "--set", "shots[x].time_s=1", "--quiet")
    assert_bad_input(proc, "shots[x]")


# --- a short real run -----------------------------------------------------------------------------

@pytest.fixture(scope="module")
def real_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    scene = out / "small.toml"
    scene.write_text(SMALL)
    paths = {"summary": out / "out" / "summary.json", "state": out / "out" / "state.npz",
             "trajectory": out / "out" / "traj.npz"}
    proc = shatterbox("run", scene, "--arch", "cpu", "--precision", "f32", "--set", "sim.seed=3", "--quiet",
                      "--summary", paths["summary"], "--state", paths["state"], "--trajectory", paths["trajectory"],
                      timeout=300)
    assert proc.returncode == 0, proc.stderr
    return proc, scene, paths


@pytest.fixture(scope="module")
def summary(real_run):
    return json.loads(real_run[2]["summary"].read_text())


@pytest.fixture(scope="module")
def state(real_run):
    with np.load(real_run[2]["state"]) as data:
        return {k: data[k] for k in data.files}


@pytest.fixture(scope="module")
def traj(real_run):
    with np.load(real_run[2]["trajectory"]) as data:
        return {k: data[k] for k in data.files}


def test_run_succeeds_quietly(real_run):
    proc, _, paths = real_run
    assert "Traceback" not in proc.stderr
    assert "error" not in proc.stderr.lower()
    assert "warning" not in proc.stderr.lower()  # the default dt is within the stability estimate
    assert '"elements"' not in proc.stdout  # with --summary the JSON goes to the file
    for path in paths.values():
        assert path.is_file() and path.stat().st_size > 0


def test_summary_counts(summary):
    required = ["elements", "bonds", "bonds_broken", "broken_by", "fragments", "steps", "dt", "sim_time_s",
                "wall_time_s", "element_steps_per_s", "kinetic_energy_j", "max_speed_m_s", "arch", "precision"]
    assert not [k for k in required if k not in summary]
    n = summary["elements"]
    assert isinstance(n, int) and 0 < n <= 64
    assert summary["elements_requested"] == 64
    assert summary["bonds"] > n  # Delaunay edges of a packed box: several per element
    assert 0 <= summary["bonds_broken"] <= summary["bonds"]
    assert set(summary["broken_by"]) == {"stretch", "bend", "twist"}
    assert all(isinstance(v, int) and v >= 0 for v in summary["broken_by"].values())
    assert sum(summary["broken_by"].values()) == summary["bonds_broken"]
    assert summary["balls_launched"] == 1
    assert summary["completed"] is True
    assert summary["scene"] == "small"


def test_summary_fragments(summary):
    frags = summary["fragments"]
    assert isinstance(frags, list) and frags
    assert all(isinstance(c, int) and c >= 1 for c in frags)
    assert frags == sorted(frags, reverse=True)  # largest first
    assert sum(frags) == summary["elements"]
    assert summary["fragment_count"] == len(frags)
    if summary["bonds_broken"] == 0:
        assert len(frags) == 1


def test_summary_timing(summary):
    steps_per_frame = math.ceil((1 / 60) / summary["stable_dt_estimate_s"])
    assert summary["frames"] == FRAMES
    assert summary["steps_per_frame"] == steps_per_frame
    assert summary["steps"] == FRAMES * steps_per_frame
    assert summary["dt"] == pytest.approx(1 / (60 * steps_per_frame), rel=1e-12)
    assert summary["stable_dt_estimate_s"] * 0.99 < summary["dt"] <= summary["stable_dt_estimate_s"]
    assert summary["sim_time_s"] == pytest.approx(summary["steps"] * summary["dt"], rel=1e-5)
    assert summary["sim_time_s"] == pytest.approx(FRAMES / 60, rel=1e-5)
    assert summary["wall_time_s"] > 0
    assert summary["element_steps_per_s"] == pytest.approx(
        summary["elements"] * summary["steps"] / summary["wall_time_s"], rel=1e-9)


def test_summary_physics_and_backend(summary):
    ball_mass = 7800 * 4 / 3 * math.pi * 0.08 ** 3
    ball_ke = 0.5 * ball_mass * 15.0 ** 2
    ke = summary["kinetic_energy_j"]
    assert math.isfinite(ke) and 0 < ke <= 1.05 * ball_ke + 10  # no energy from nowhere
    assert 0 < summary["max_speed_m_s"] < 40  # the 15 m/s ball is the fastest thing, give or take rebounds
    assert summary["arch"] == "x64"  # --arch cpu
    assert summary["precision"] == "f32"  # --precision f32 overrides the scene's f64
    assert summary["seed"] == 3  # --set sim.seed=3
    assert summary["integrator"] == "verlet"


def test_state_file(state, summary):
    required = ["elem_pos", "elem_pos0", "elem_quat", "elem_vel", "bond_pairs", "bond_intact", "bond_level",
                "bond_strength", "fragment_id"]
    assert not [k for k in required if k not in state]
    n, m = summary["elements"], summary["bonds"]
    assert state["elem_pos"].shape == (n, 3)
    assert state["elem_pos0"].shape == (n, 3)
    assert state["elem_vel"].shape == (n, 3)
    assert state["elem_quat"].shape == (n, 4)
    assert state["elem_pos"].dtype == np.float32  # --precision f32
    assert state["bond_pairs"].shape == (m, 2)
    for key in ("bond_intact", "bond_level", "bond_strength"):
        assert state[key].shape == (m,), key
    assert state["bond_intact"].dtype == bool
    assert state["fragment_id"].shape == (n,)
    for key in ("elem_pos", "elem_pos0", "elem_quat", "elem_vel", "bond_strength"):
        assert np.all(np.isfinite(state[key])), key
    pairs = state["bond_pairs"]
    assert pairs.min() >= 0 and pairs.max() < n and np.all(pairs[:, 0] != pairs[:, 1])
    assert np.allclose(np.linalg.norm(state["elem_quat"], axis=1), 1.0, atol=1e-4)
    assert np.all(state["bond_strength"] > 0)
    assert int((~state["bond_intact"]).sum()) == summary["bonds_broken"]
    assert np.bincount(state["fragment_id"]).tolist() == summary["fragments"]
    assert float(state["time_s"]) == pytest.approx(summary["sim_time_s"], rel=1e-6)


def test_state_initial_positions_fill_the_wall(state):
    pos0 = state["elem_pos_packed"]  # wall [0.2, 0.2, 0.08] m with its bottom face centred on the origin
    # the wall settles under its weight before t = 0 by well under a millimetre
    assert np.abs(state["elem_pos0"] - pos0).max() < 1e-3
    assert np.all(np.abs(pos0[:, 0]) <= 0.1 + 1e-9)
    assert np.all(np.abs(pos0[:, 2]) <= 0.04 + 1e-9)
    assert np.all(pos0[:, 1] >= -1e-9) and np.all(pos0[:, 1] <= 0.2 + 1e-9)
    d = np.linalg.norm(pos0[:, None] - pos0[None], axis=-1) + np.eye(len(pos0))
    assert d.min() >= 2 * 0.017 * 0.99  # packed without overlap


def test_trajectory_file(traj, state, summary):
    n, frames = summary["elements"], FRAMES + 1  # includes the initial frame
    assert traj["elem_pos"].shape == (frames, n, 3)
    assert traj["elem_quat"].shape == (frames, n, 4)
    assert traj["ball_pos"].shape == (frames, N_BALL_SLOTS, 3)
    assert traj["time_s"].shape == (frames,)
    assert traj["time_s"][0] == 0.0
    assert np.allclose(np.diff(traj["time_s"]), 1 / 60, rtol=1e-4)
    assert traj["time_s"][-1] == pytest.approx(summary["sim_time_s"], rel=1e-5)
    # first frame is the packed wall, last frame is the final state
    assert np.allclose(traj["elem_pos"][0], state["elem_pos0"], atol=1e-6)
    assert np.allclose(traj["elem_pos"][-1], state["elem_pos"], atol=1e-6)
    assert np.allclose(traj["elem_quat"][-1], state["elem_quat"], atol=1e-6)
    assert np.array_equal(traj["bond_pairs"], state["bond_pairs"])
    # the ball starts where the scene puts it and flies towards -z
    assert np.allclose(traj["ball_pos"][0, 0], [0.0, 0.1, 0.2], atol=1e-6)
    assert traj["ball_pos"][-1, 0, 2] < traj["ball_pos"][0, 0, 2]


# --- summary on stdout ----------------------------------------------------------------------------

@pytest.fixture(scope="module")
def stdout_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("stdout")
    scene = out / "small.toml"
    scene.write_text(SMALL)
    proc = shatterbox("run", scene, "--frames", "1", "--precision", "f32", timeout=300)
    assert proc.returncode == 0, proc.stderr
    return proc, scene


def _json_part(stdout: str) -> str:
    lines = stdout.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("{"))
    return "\n".join(lines[start:])


def test_summary_printed_on_stdout(stdout_run):
    proc, scene = stdout_run
    summary = json.loads(_json_part(proc.stdout))
    assert summary["frames"] == 1  # --frames overrides sim.frames
    assert summary["steps"] == summary["steps_per_frame"]
    assert summary["scene_file"] == str(scene)
    assert sum(summary["fragments"]) == summary["elements"]


def test_stdout_is_only_json(stdout_run):
    summary = json.loads(stdout_run[0].stdout)
    assert summary["frames"] == 1


def test_map_flag_groups_the_wall(tmp_path):
    path = tmp_path / "small.toml"
    path.write_text(SMALL)
    out = tmp_path / "s.json"
    proc = shatterbox("run", path, "--frames", "0", "--quiet", "--map", ROOT / "maps" / "upper_half_brittle.png",
                      "--summary", out)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(out.read_text())
    assert summary["strategy"] == "hierarchical" and summary["map"].endswith("upper_half_brittle.png")
    assert summary["levels"] >= 2 and sum(summary["bonds_per_level"]) == summary["bonds"]
    assert 0.0 < summary["hard_elements"] < summary["elements"]
    assert summary["shape_iou"] == pytest.approx(summary["hard_elements"] / summary["elements"], abs=0.05)
    bad = shatterbox("run", path, "--frames", "0", "--quiet", "--map", tmp_path / "nope.png")
    assert bad.returncode == 2 and "nope.png" in bad.stderr and "Traceback" not in bad.stderr


def test_run_does_no_rendering_work():
    """`shatterbox run` builds no Voronoi cells and never imports the renderer or the video writer."""
    code = ("import sys; import sim.build.voronoi as v; calls = []; f = v.clipped_voronoi_cells; "
            "v.clipped_voronoi_cells = lambda *a, **k: calls.append(1) or f(*a, **k); "
            "from app.commands.cli import main; rc = main(['run', sys.argv[1], '--frames', '1', '--quiet']); "
            "bad = [m for m in ('app.render.scene_draw', 'app.render.viewers', 'imageio') if m in sys.modules]; "
            "print('RESULT', rc, len(calls), bad)")
    proc = subprocess.run([sys.executable, "-c", code, str(ROOT / "tests" / "scenes" / "tiny_wall.toml")], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    line = [ln for ln in (proc.stdout + proc.stderr).splitlines() if ln.startswith("RESULT")]  # main() sends stdout to stderr
    assert line, proc.stderr
    assert line[0] == "RESULT 0 0 []", line[0]  # exit 0, no cells built, no renderer imported
