"""`shatterbox record`: offscreen video of a small wall as MP4, GIF and PNG frames, bad input, and an
interrupted recording that still leaves a playable file.

Rendering needs GGUI to open a hidden window (a Vulkan driver, e.g. Debian's lavapipe); the tests
that render are skipped when that fails, unless SHATTERBOX_REQUIRE_VULKAN=1, where they fail.
"""
import json
import subprocess
import sys

import numpy as np
import pytest
from conftest import ROOT, SCENES, require_offscreen


W, H, FRAMES, FPS = 160, 120, 4, 30

@pytest.fixture(scope="module")
def offscreen():
    require_offscreen()


@pytest.fixture(scope="module")
def scene_file():
    return SCENES / "tiny_wall.toml"  # 120 elements hit by one ball at t = 0


def record(*args, timeout=180):
    return subprocess.run([sys.executable, "-m", "app", "record", *map(str, args)], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout)


def small(scene_file, out):
    return record(scene_file, "--frames", FRAMES, "--fps", FPS, "--size", f"{W}x{H}", "--out", out, "--quiet")


def read_video(path):
    import imageio.v2 as iio
    reader = iio.get_reader(path)
    try:
        frames = [np.asarray(f) for f in reader]
        return frames, reader.get_meta_data()
    finally:
        reader.close()


def test_mp4_has_exact_frames_size_and_fps(offscreen, scene_file, tmp_path):
    out = tmp_path / "clips" / "tiny.mp4"
    proc = small(scene_file, out)
    assert proc.returncode == 0, proc.stderr
    frames, meta = read_video(out)
    assert len(frames) == FRAMES
    assert all(f.shape == (H, W, 3) for f in frames)
    assert meta["fps"] == pytest.approx(FPS)
    assert frames[0].std() > 5  # a picture, not a blank frame
    summary = json.loads((tmp_path / "clips" / "tiny.json").read_text())
    assert summary["video_frames"] == FRAMES and summary["frames"] == FRAMES
    assert summary["video_fps"] == FPS and summary["video_size"] == [W, H]
    assert summary["completed"] is True and summary["render_time_per_frame_s"] > 0
    assert summary["sim_time_s"] == pytest.approx(FRAMES / FPS)  # --fps is also the simulated frame rate
    assert summary["elements"] > 100 and "bonds_broken" in summary


@pytest.mark.parametrize("kind", ["gif", "png"])
def test_gif_and_png_folder(offscreen, scene_file, tmp_path, kind):
    if kind == "gif":
        out, spath = tmp_path / "tiny.gif", tmp_path / "tiny.json"
    else:
        out, spath = tmp_path / "frames", tmp_path / "frames" / "summary.json"
    proc = small(scene_file, f"{out}/" if kind == "png" else out)
    assert proc.returncode == 0, proc.stderr
    if kind == "gif":
        frames, _ = read_video(out)  # the ball moves every frame, so the GIF encoder merges none
    else:
        import imageio.v2 as iio
        frames = [iio.imread(p) for p in sorted(out.glob("frame_*.png"))]
    assert len(frames) == FRAMES
    assert all(f.shape[:2] == (H, W) for f in frames)
    assert json.loads(spath.read_text())["video_frames"] == FRAMES


@pytest.mark.parametrize("flags, fragment", [
    (["--size", "161x120"], "--size"),
    (["--size", "big"], "--size"),
    (["--fps", "0"], "--fps"),
    (["--out", "x.avi"], "--out"),
    (["--frames", "2", "--seconds", "1"], "--seconds"),
])
def test_bad_input_exits_2(scene_file, tmp_path, flags, fragment):
    flags = [tmp_path / f if f == "x.avi" else f for f in flags]
    proc = record(scene_file, *flags)
    assert proc.returncode == 2, proc.stderr
    assert fragment in proc.stderr and "Traceback" not in proc.stderr


def test_unwritable_output_folder_exits_2(scene_file, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    proc = record(scene_file, "--out", blocker / "sub" / "x.mp4")
    assert proc.returncode == 2, proc.stderr
    assert "--out" in proc.stderr and "Traceback" not in proc.stderr


def test_interrupted_recording_is_playable(offscreen, scene_file, tmp_path):
    from app.commands.cli import build_parser
    from app.commands.record import record_scene

    out = tmp_path / "cut.mp4"
    args = build_parser().parse_args(["record", str(scene_file), "--frames", "6", "--fps", str(FPS),
                                      "--size", f"{W}x{H}", "--out", str(out), "--quiet"])

    def interrupt(count, image):
        assert image.shape == (H, W, 3)
        if count == 2:
            raise KeyboardInterrupt

    assert record_scene(args, on_frame=interrupt) == 130
    frames, meta = read_video(out)
    assert len(frames) == 2 and meta["fps"] == pytest.approx(FPS)
    summary = json.loads((tmp_path / "cut.json").read_text())
    assert summary["completed"] is False and summary["video_frames"] == 2 and summary["frames"] == 2


def test_cli_colour_modes_match_the_renderer():
    from app.commands.record import COLOR_MODES
    from app.render.scene_draw import COLOR_MODES as RENDER_MODES
    assert COLOR_MODES == RENDER_MODES


@pytest.mark.slow
def test_camera_and_debris_flags(offscreen, scene_file, tmp_path):
    out = tmp_path / "view.mp4"
    proc = record(scene_file, "--frames", 2, "--size", f"{W}x{H}", "--out", out, "--quiet", "--debris",
                  "--camera-position", "0.5,0.4,1.2", "--camera-lookat", "0,0.15,0", "--fov", "30")
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((tmp_path / "view.json").read_text())
    assert summary["camera"] == {"position_m": [0.5, 0.4, 1.2], "lookat_m": [0.0, 0.15, 0.0], "up": [0.0, 1.0, 0.0],
                                 "fov_deg": 30.0}
    assert summary["debris_enabled"] is True
    bad = record(scene_file, "--camera-position", "1,2", "--out", tmp_path / "x.mp4")
    assert bad.returncode == 2 and "X,Y,Z" in bad.stderr
