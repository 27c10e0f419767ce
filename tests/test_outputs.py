"""Nothing lost: an output file that exists is kept (the new one gets the next free name, said on
stdout) unless --overwrite; files are written whole or not at all; the same scene and seed give
bit-identical state and trajectory files in two runs on the CPU."""
import argparse
import io
import json
import subprocess
import sys

import numpy as np
import pytest
from conftest import ROOT, SCENES

from app.commands.cli import build_parser
from app.commands.outputs import claim, free_path, numbered
from sim.measure.io import save_npz, save_summary

SCENE = """\
name = "repeat"

[wall]
size_m = [0.2, 0.2, 0.08]
elements = 64

[sim]
frames = 4

[[shots]]
position_m = [0.0, 0.1, 0.2]
velocity_m_s = [0.0, 0.0, -15.0]
"""


def test_the_next_free_name_skips_files_companions_and_full_folders(tmp_path):
    video = tmp_path / "default.mp4"
    assert free_path(video) == video
    video.write_bytes(b"old")
    assert free_path(video) == tmp_path / "default-2.mp4"
    (tmp_path / "default-3.json").write_text("{}")  # a summary without its video also holds the name
    (tmp_path / "default-2.mp4").write_bytes(b"old")
    assert free_path(video, lambda p: [p.with_suffix(".json")]) == tmp_path / "default-4.mp4"
    frames = tmp_path / "frames"
    frames.mkdir()
    assert free_path(frames) == frames  # an empty folder loses nothing
    (frames / "frame_00000.png").write_bytes(b"png")
    assert free_path(frames) == numbered(frames, 2) == tmp_path / "frames-2"


def test_claim_says_where_it_writes_and_overwrite_keeps_the_name(tmp_path):
    path = tmp_path / "state.npz"
    path.write_bytes(b"old")
    note = io.StringIO()
    assert claim(path, overwrite=False, note=note) == tmp_path / "state-2.npz"
    assert note.getvalue() == f"shatterbox: {path} exists; writing {tmp_path / 'state-2.npz'} instead " \
                              f"(--overwrite replaces it)\n"
    note = io.StringIO()
    assert claim(path, overwrite=True, note=note) == path and note.getvalue() == ""
    assert path.read_bytes() == b"old"  # claiming writes nothing


@pytest.mark.parametrize("command", [["run", "s.toml"], ["record", "s.toml"], ["batch", "b.toml"]])
def test_every_command_that_writes_files_takes_overwrite(command):
    parser = build_parser()
    assert parser.parse_args(command).overwrite is False
    assert parser.parse_args(command + ["--overwrite"]).overwrite is True


def test_npz_files_are_the_same_bytes_for_the_same_arrays_and_load_back(tmp_path):
    arrays = {"pos": np.arange(12.0).reshape(4, 3), "intact": np.array([True, False]), "t": np.float64(0.5)}
    first, second = save_npz(tmp_path / "a.npz", arrays), save_npz(tmp_path / "b.npz", arrays)
    assert first.read_bytes() == second.read_bytes()
    with np.load(first) as data:
        assert sorted(data.files) == ["intact", "pos", "t"]
        np.testing.assert_array_equal(data["pos"], arrays["pos"])
        assert data["intact"].dtype == bool and data["t"] == 0.5
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.npz", "b.npz"]  # no temporary file left


def test_a_write_that_fails_leaves_the_old_file_whole(tmp_path):
    path = tmp_path / "summary.json"
    save_summary(path, {"completed": True})
    with pytest.raises(TypeError):
        save_summary(path, {"completed": object()})  # not JSON: fails before anything is moved into place
    assert json.loads(path.read_text()) == {"completed": True}
    assert [p.name for p in tmp_path.iterdir()] == ["summary.json"]


@pytest.mark.parametrize("flag", ["--summary", "--state", "--trajectory"])
def test_an_output_path_that_cannot_be_written_is_refused_before_the_run(tmp_path, monkeypatch, capsys, flag):
    from app.commands import cli

    def refuse_build(*args, **kwargs):
        raise AssertionError("built the simulation for a run whose output cannot be written")

    monkeypatch.setattr("app.commands.run.build_simulation", refuse_build)
    scene = tmp_path / "repeat.toml"
    scene.write_text(SCENE)
    (tmp_path / "plain_file").write_text("not a folder")
    assert cli.main(["run", str(scene), "--quiet", flag, str(tmp_path / "plain_file" / "out")]) == 2
    error = capsys.readouterr().err
    assert error.startswith(f"shatterbox: error: {flag}: cannot create the output folder") and error.count("\n") == 1


def shatterbox(*args):
    return subprocess.run([sys.executable, "-m", "app", *map(str, args)], cwd=ROOT, capture_output=True,
                          text=True, timeout=300)


def test_running_twice_keeps_the_first_files_and_gives_the_same_bytes(tmp_path):
    scene = tmp_path / "repeat.toml"
    scene.write_text(SCENE)
    out = {name: tmp_path / "out" / name for name in ("summary.json", "state.npz", "trajectory.npz")}
    argv = ["run", scene, "--arch", "cpu", "--quiet", "--set", "sim.seed=5", "--summary", out["summary.json"],
            "--state", out["state.npz"], "--trajectory", out["trajectory.npz"]]
    first = shatterbox(*argv)
    assert first.returncode == 0, first.stderr
    assert first.stdout == ""
    before = {name: path.read_bytes() for name, path in out.items()}
    second = shatterbox(*argv)
    assert second.returncode == 0, second.stderr
    again = {name: numbered(path, 2) for name, path in out.items()}
    assert second.stdout.splitlines() == [f"shatterbox: {out[n]} exists; writing {again[n]} instead (--overwrite "
                                          f"replaces it)" for n in out]
    assert {name: path.read_bytes() for name, path in out.items()} == before  # the first run's files, untouched
    for name in ("state.npz", "trajectory.npz"):  # the same scene and seed: the same bits
        assert again[name].read_bytes() == before[name], name
    with np.load(out["state.npz"]) as state:
        assert state["bond_intact"].size > 100 and not state["bond_intact"].all()  # the ball broke bonds
    summaries = [json.loads(p.read_text()) for p in (out["summary.json"], again["summary.json"])]
    assert summaries[0]["bonds_broken"] == summaries[1]["bonds_broken"] > 0
    third = shatterbox(*argv, "--overwrite")
    assert third.returncode == 0 and third.stdout == "", third.stderr
    assert not numbered(out["state.npz"], 3).exists()
    assert out["state.npz"].read_bytes() == before["state.npz"]


class FlatViewer:
    """Draws a grey frame: record's file handling without a Vulkan renderer."""
    color_mode = "material"

    def begin(self):
        pass

    def draw(self, sim):
        pass

    def frame(self):
        return np.full((48, 64, 3), 128, np.uint8)

    def close(self):
        pass


def test_recording_twice_writes_a_new_name_and_overwrite_replaces(tmp_path):
    from app.commands.record import record_scene

    video = tmp_path / "clip.gif"

    def record(*flags):
        args = build_parser().parse_args(["record", str(SCENES / "tiny_wall.toml"), "--frames", "1", "--quiet",
                                          "--arch", "cpu", "--out", str(video), *flags])
        args.stdout = io.StringIO()
        assert record_scene(args, viewer=FlatViewer()) == 0
        return args.stdout.getvalue()

    assert record() == ""
    first = video.read_bytes()
    video.with_suffix(".json").write_text('{"kept": true}')  # marks the first summary
    assert record() == f"shatterbox: {video} exists; writing {tmp_path / 'clip-2.gif'} instead " \
                       f"(--overwrite replaces it)\n"
    assert video.read_bytes() == first and json.loads(video.with_suffix(".json").read_text()) == {"kept": True}
    assert json.loads((tmp_path / "clip-2.json").read_text())["video_path"] == str(tmp_path / "clip-2.gif")
    assert record("--overwrite") == ""
    assert json.loads(video.with_suffix(".json").read_text())["video_frames"] == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["clip-2.gif", "clip-2.json", "clip.gif", "clip.json"]
