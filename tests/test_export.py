"""`shatterbox export` and `record --export`: glTF 2.0 and USD files that pass the formats' own
validators (the Khronos glTF-Validator, usd-core's UsdValidation validators as `usdchecker` runs
them) and read back, through pygltflib and usd-core, to the poses of `shatterbox run --trajectory`
at frames 0, k and last within 1e-5 m; frame k at exactly k / fps; element facts in the files;
bad paths exit 2; an interrupted export still writes its file; debris pieces keep their identity.

The glTF-Validator runs on node (tests/tools/gltf_validator, installed by .ci/run with npm): without
it those checks are skipped, or fail with SHATTERBOX_REQUIRE_GLTF_VALIDATOR=1 (CI sets it).
"""
import json
import os
import subprocess
import sys

import numpy as np
import pytest
from conftest import ROOT, SCENES, require_offscreen

from app.export.check import check_gltf, check_usd, gltf_validator_available
from app.export.read import GltfFile, usd_element_positions

TINY = SCENES / "tiny_wall.toml"
FRAMES = 6


def require_gltf_validator():
    if not gltf_validator_available():
        message = "the Khronos glTF-Validator is not installed (npm install --prefix tests/tools/gltf_validator)"
        if os.environ.get("SHATTERBOX_REQUIRE_GLTF_VALIDATOR") == "1":
            pytest.fail(message)
        pytest.skip(message)


def shatterbox(*args, timeout=600):
    return subprocess.run([sys.executable, "-m", "app", *map(str, args)], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout)


def export_and_trajectory(folder, scene, frames, outs, *flags):
    """Export `outs` from one process and write the trajectory and state from another `run`."""
    res = shatterbox("export", scene, "--frames", frames, *[a for o in outs for a in ("--out", folder / o)],
                     "--summary", folder / "export.json", "--quiet", *flags)
    assert res.returncode == 0, res.stderr[-2000:]
    res = shatterbox("run", scene, "--frames", frames, "--trajectory", folder / "traj.npz", "--state",
                     folder / "state.npz", "--summary", folder / "run.json", "--quiet", *flags)
    assert res.returncode == 0, res.stderr[-2000:]
    return np.load(folder / "traj.npz"), np.load(folder / "state.npz"), json.loads((folder / "export.json").read_text())


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    folder = tmp_path_factory.mktemp("export")
    traj, state, summary = export_and_trajectory(folder, TINY, FRAMES, ["tiny.glb", "tiny.gltf", "tiny.usda", "tiny.usd"])
    return folder, traj, state, summary


def same_turn(q1, q2):
    """|<q1, q2>| per quaternion: 1 when they are the same rotation (q and -q are)."""
    return np.abs(np.einsum("...i,...i->...", q1, q2))


@pytest.mark.parametrize("name", ["tiny.glb", "tiny.gltf"])
def test_gltf_reads_back_to_the_trajectory_frame_exact(tiny, name):
    folder, traj, _, summary = tiny
    times, pos, quat = GltfFile(folder / name).element_poses()
    assert summary["export_frames"] == FRAMES + 1 == len(times) == len(traj["elem_pos"])
    fps = 60.0
    assert np.array_equal(times, (np.arange(FRAMES + 1) / fps).astype(np.float32).astype(np.float64))
    for k in (0, FRAMES // 2, FRAMES):
        assert np.abs(pos[k] - traj["elem_pos"][k]).max() <= 1e-5
        assert np.abs(same_turn(quat[k], traj["elem_quat"][k]) - 1.0).max() <= 1e-5
    assert np.abs(pos[-1] - pos[0]).max() > 1e-3  # the wall moved: the check above could fail


@pytest.mark.parametrize("name", ["tiny.usda", "tiny.usd"])
def test_usd_reads_back_to_the_trajectory_frame_exact(tiny, name):
    folder, traj, _, _ = tiny
    frames = [0, FRAMES // 2, FRAMES]
    pos = usd_element_positions(folder / name, frames)
    assert pos.shape == (3,) + traj["elem_pos"].shape[1:]
    assert np.abs(pos - traj["elem_pos"][frames]).max() <= 1e-5
    from pxr import Usd
    stage = Usd.Stage.Open(str(folder / name))
    assert stage.GetTimeCodesPerSecond() == stage.GetFramesPerSecond() == 60.0
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (0, FRAMES)


@pytest.mark.parametrize("name", ["tiny.glb", "tiny.gltf"])
def test_gltf_passes_the_khronos_validator(tiny, name):
    require_gltf_validator()
    errors, warnings, messages = check_gltf(tiny[0] / name)
    assert (errors, warnings) == (0, 0), messages[:5]


@pytest.mark.parametrize("name", ["tiny.usda", "tiny.usd"])
def test_usd_passes_usdchecker(tiny, name):
    errors, warnings, messages = check_usd(tiny[0] / name)
    assert (errors, warnings) == (0, 0), messages[:5]


def test_the_validators_find_broken_files(tmp_path, tiny):
    """The checks above could fail: a stage without units and a glb cut short are caught."""
    from pxr import Usd, UsdGeom
    stage = Usd.Stage.CreateNew(str(tmp_path / "bare.usda"))
    UsdGeom.Xform.Define(stage, "/World")
    stage.Save()
    errors, _, messages = check_usd(tmp_path / "bare.usda")
    assert errors >= 2 and any("metersPerUnit" in m for m in messages)
    if gltf_validator_available():
        data = (tiny[0] / "tiny.glb").read_bytes()
        (tmp_path / "cut.glb").write_bytes(data[:len(data) // 2])
        assert check_gltf(tmp_path / "cut.glb")[0] > 0


def test_element_facts_and_colour_modes_are_in_the_files(tiny):
    folder, _, state, summary = tiny
    g = GltfFile(folder / "tiny.glb")
    nodes = [g.gltf.nodes[i] for i in g.element_nodes()]
    assert [n.extras["element"] for n in nodes] == list(range(len(state["elem_pos"])))
    assert [n.extras["fragment_id"] for n in nodes] == state["fragment_id"].tolist()
    # first break time of each element's bonds
    broken = ~state["bond_intact"]
    t = np.full(len(nodes), np.inf)
    for (a, b), gone, when in zip(state["bond_pairs"], broken, state["bond_broken_time"]):
        if gone:
            t[a], t[b] = min(t[a], when), min(t[b], when)
    got = np.array([n.extras.get("break_time_s", np.inf) for n in nodes])  # absent: no bond of it broke
    assert np.array_equal(np.isfinite(got), np.isfinite(t)) and np.isfinite(t).sum() > 10
    assert np.allclose(got[np.isfinite(t)], t[np.isfinite(t)], rtol=1e-6)
    variants = [v["name"] for v in g.gltf.extensions["KHR_materials_variants"]["variants"]]
    assert variants == ["material", "map", "fragment", "level", "strength"]
    from pxr import Usd
    stage = Usd.Stage.Open(str(folder / "tiny.usda"))
    world = stage.GetDefaultPrim()
    modes = world.GetVariantSets().GetVariantSet("colorMode")
    assert modes.GetVariantNames() == sorted(variants) and modes.GetVariantSelection() == "material"
    cell = world.GetPrimAtPath("Wall/element_00003/cell")
    assert cell.GetAttribute("primvars:shatterbox:fragmentId").Get() == int(state["fragment_id"][3])
    seen = {}
    for mode in variants:  # each variant gives every cell its colour
        modes.SetVariantSelection(mode)
        seen[mode] = [tuple(c.GetAttribute("primvars:displayColor").Get()[0]) for c in
                      (world.GetPrimAtPath(f"Wall/element_{i:05d}/cell") for i in range(len(nodes)))]
    assert len({tuple(v) for v in seen.values()}) >= 3


def test_balls_show_from_their_launch(tiny):
    g = GltfFile(tiny[0] / "tiny.glb")
    ball = next(i for i, n in enumerate(g.gltf.nodes) if n.name == "ball_00")
    times, scale = g.channels[(ball, "scale")]
    assert np.allclose(scale, 0.06)  # tiny_wall's ball flies from t = 0, radius 0.06 m


def test_bad_export_paths_exit_2_before_simulating(tmp_path):
    res = shatterbox("export", TINY, "--out", tmp_path / "wall.fbx")
    assert res.returncode == 2 and "--out" in res.stderr and ".fbx" in res.stderr and "Traceback" not in res.stderr
    res = shatterbox("export", TINY, "--out", tmp_path / "a.glb", "--out", tmp_path / "a.glb")
    assert res.returncode == 2 and "twice" in res.stderr
    (tmp_path / "folder.glb").mkdir()
    res = shatterbox("export", TINY, "--out", tmp_path / "folder.glb", "--overwrite")
    assert res.returncode == 2 and "folder" in res.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["folder.glb"]


def test_an_existing_export_is_kept_and_an_interrupted_one_still_written(tmp_path, monkeypatch):
    from app.commands.cli import main
    from sim.simulation import Simulation
    (tmp_path / "wall.glb").write_bytes(b"earlier")
    calls = {"n": 0}
    step_frame = Simulation.step_frame

    def interrupt_third(self):
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        step_frame(self)
    monkeypatch.setattr(Simulation, "step_frame", interrupt_third)
    code = main(["export", str(TINY), "--frames", "10", "--out", str(tmp_path / "wall.glb"), "--quiet",
                 "--summary", str(tmp_path / "s.json")])
    assert code == 130
    assert (tmp_path / "wall.glb").read_bytes() == b"earlier"
    summary = json.loads((tmp_path / "s.json").read_text())
    assert summary["completed"] is False and summary["export_paths"] == [str(tmp_path / "wall-2.glb")]
    assert len(GltfFile(tmp_path / "wall-2.glb").element_poses()[0]) == 3  # frame 0 and the 2 frames done


def test_record_export_bakes_the_video_frames(tmp_path):
    require_offscreen()
    res = shatterbox("record", TINY, "--frames", 3, "--size", "160x120", "--out", tmp_path / "r.mp4",
                     "--export", tmp_path / "r.glb", "--export", tmp_path / "r.usdc", "--quiet")
    assert res.returncode == 0, res.stderr[-2000:]
    summary = json.loads((tmp_path / "r.json").read_text())
    assert summary["video_frames"] == 3 and summary["export_frames"] == 4
    assert len(GltfFile(tmp_path / "r.glb").element_poses()[0]) == 4
    assert usd_element_positions(tmp_path / "r.usdc", [3]).shape[0] == 1


def test_debris_pieces_keep_their_identity_when_slots_are_reused():
    """A ring of 2 slots: piece 2 reuses slot 0; it is a new node, the old piece hides."""
    from types import SimpleNamespace

    from app.export.frames import FrameLog
    log = FrameLog.__new__(FrameLog)

    def frame(count, alive, x):
        return {"debris": {"pos": np.array([[x, 0, 0], [x, 1, 0]], np.float32), "quat": np.tile(np.float32([1, 0, 0, 0]), (2, 1)),
                           "scale": np.float32([0.5, 0.25]), "owner": np.array([7, 8]), "alive": np.array(alive), "count": count}}
    log._frames = [frame(1, [True, False], 0.0), frame(2, [True, True], 1.0), frame(3, [True, True], 2.0)]
    d = log._debris(SimpleNamespace(cells=None, elem_radius=0.01))
    assert d.owner.tolist() == [7, 8, 7]  # pieces 0, 1 and 2 (slot 0 again)
    assert d.visible.tolist() == [[True, False, False], [True, True, False], [False, True, True]]
    assert d.pos[0, 1, 1] == 1.0 and d.pos[2, 0, 0] == 1.0  # hidden pieces hold their nearest shown pose


def test_quaternions_are_made_sign_continuous_and_the_sphere_faces_out():
    from app.export.frames import continuous
    from app.render.shapes import icosphere
    q = np.array([[[1, 0, 0, 0]], [[-0.99, -0.14, 0, 0]], [[0.98, 0.2, 0, 0]]], np.float32)
    c = continuous(q)
    assert (np.einsum("fni,fni->fn", c[1:], c[:-1]) > 0).all() and np.allclose(np.abs(c), np.abs(q))
    v, t = icosphere(2)
    assert len(t) == 320 and np.allclose(np.linalg.norm(v, axis=1), 1.0)
    a, b, cc = v[t[:, 0]], v[t[:, 1]], v[t[:, 2]]
    assert (np.einsum("ij,ij->i", np.cross(b - a, cc - a), a + b + cc) > 0).all()


@pytest.mark.slow
def test_default_scene_exports_pass_both_validators_and_read_back_frame_exact(tmp_path):
    """The default scene, 8 frames; its trajectory from the same process (`export --trajectory`:
    that a separate `run` gives the same frames is the small wall's test above)."""
    frames = 8
    res = shatterbox("export", ROOT / "scenes" / "default.toml", "--frames", frames, "--out", tmp_path / "default.glb",
                     "--out", tmp_path / "default.usd", "--trajectory", tmp_path / "traj.npz", "--quiet",
                     "--summary", tmp_path / "export.json")
    assert res.returncode == 0, res.stderr[-2000:]
    traj = np.load(tmp_path / "traj.npz")
    _, pos, quat = GltfFile(tmp_path / "default.glb").element_poses()
    usd = usd_element_positions(tmp_path / "default.usd", [0, frames // 2, frames])
    for j, k in enumerate((0, frames // 2, frames)):
        assert np.abs(pos[k] - traj["elem_pos"][k]).max() <= 1e-5
        assert np.abs(same_turn(quat[k], traj["elem_quat"][k]) - 1.0).max() <= 1e-5
        assert np.abs(usd[j] - traj["elem_pos"][k]).max() <= 1e-5
    assert check_usd(tmp_path / "default.usd")[:2] == (0, 0)
    require_gltf_validator()
    errors, warnings, messages = check_gltf(tmp_path / "default.glb")
    assert (errors, warnings) == (0, 0), messages[:5]


def test_explicit_elements_export_as_spheres(tmp_path):
    """A scene without a wall has no cells: each element is a sphere of its radius in both files."""
    scene = tmp_path / "two.toml"
    scene.write_text('name = "two"\n[elements]\npositions_m = [[0.0, 0.5, 0.0], [0.034, 0.5, 0.0]]\n'
                     '[bonds]\npairs = [[0, 1]]\n[sim]\nframes = 2\n')
    res = shatterbox("export", scene, "--out", tmp_path / "two.glb", "--out", tmp_path / "two.usda", "--quiet",
                     "--summary", tmp_path / "s.json")
    assert res.returncode == 0, res.stderr[-2000:]
    g = GltfFile(tmp_path / "two.glb")
    tris, _ = g.world_triangles(0, include=("element",))
    centre = tris.reshape(-1, 3).mean(axis=0)
    assert np.allclose(centre, [0.017, 0.5, 0.0], atol=1e-3)  # two spheres of r = 0.017 m about their centres
    assert np.linalg.norm(tris.reshape(-1, 3) - [0.0, 0.5, 0.0], axis=1).min() < 0.0171
    assert check_usd(tmp_path / "two.usda")[:2] == (0, 0)
    if gltf_validator_available():
        assert check_gltf(tmp_path / "two.glb")[:2] == (0, 0)
