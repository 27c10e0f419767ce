"""The real app window under Xvfb, driven with xdotool: a paint stroke regroups without moving any
element, a click on the wall fires a ball that breaks it, the record toggle writes a playable MP4,
a screenshot shows the wall and the panel, Esc quits cleanly.

Needs Xvfb, xdotool and Vulkan (Debian: xvfb xdotool mesa-vulkan-drivers); skipped without them,
failed instead when SHATTERBOX_REQUIRE_APP=1 (CI sets it).
"""
import os
import shutil
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import SCENES, require_offscreen

W, H = 960, 540


def _require(tool):
    if shutil.which(tool) is None:
        if os.environ.get("SHATTERBOX_REQUIRE_APP") == "1":
            pytest.fail(f"{tool} is not installed (apt-get install xvfb xdotool)")
        pytest.skip(f"{tool} is not installed")


@pytest.fixture(scope="module")
def display():
    _require("Xvfb")
    _require("xdotool")
    require_offscreen()
    from tests.tools.xdriver import VirtualDisplay
    with VirtualDisplay("1280x800x24") as d:
        yield d


@pytest.fixture(scope="module")
def app(display, tmp_path_factory):
    from tests.tools.xdriver import AppDriver
    a = AppDriver([SCENES / "app_wall.toml", "--paused", "--size", f"{W}x{H}", "--export", "glb"], display,
                  tmp_path_factory.mktemp("app"))
    yield a
    a.close()


def wall_centre_pixel(app):
    """The front face's centre in window pixels, seen by the app's camera (from its status)."""
    x, y = app.wall_pixel(0.5, 0.5)
    assert 0.3 * W < x < W and 0 < y < H  # right of the panel
    return x, y


@pytest.mark.slow
def test_screenshot_shows_the_wall_and_the_panel(app):
    app.move(W - 20, 20)
    app.key("s")
    shot = app.wait_for(lambda s: s["last_screenshot"])["last_screenshot"]
    from PIL import Image
    img = np.asarray(Image.open(shot).convert("RGB")).astype(float)
    assert img.shape == (H, W, 3)
    cx, cy = wall_centre_pixel(app)
    wall = img[int(cy) - 60:int(cy) + 60, int(cx) - 80:int(cx) + 80]
    assert wall.std(axis=(0, 1)).min() > 8 and 80 < wall.mean() < 220  # lit stone cells, not background
    panel = img[40:H - 40, 5:int(0.25 * W)]
    assert panel.std() > 20  # text and widgets on the panel


def test_paint_stroke_regroups_without_moving_elements(app):
    before = app.status()
    cx, cy = wall_centre_pixel(app)
    app.move(cx, cy)
    app.key("p")
    app.xdo("mousedown", "1")
    for dx in range(-60, 61, 20):
        app.move(cx + dx, cy)
        time.sleep(0.1)
    app.xdo("mouseup", "1")
    after = app.wait_for(lambda s: s["regroups"] > before["regroups"])
    assert after["map_version"] > before["map_version"] and after["hard_fraction"] > 0.01
    assert after["bond_levels_sha1"] != before["bond_levels_sha1"]
    assert after["positions_sha1"] == before["positions_sha1"]  # no element moved
    assert after["color_mode"] == "map" and after["paused"]


@pytest.mark.slow
def test_click_fires_a_ball_that_breaks_the_wall_while_recording(app):
    cx, cy = wall_centre_pixel(app)
    app.move(cx + 50, cy - 40)
    app.key("f")
    app.key("v")  # start recording
    app.key("space")
    assert app.wait_for(lambda s: s["recording"] and not s["paused"])
    app.xdo("click", "1")
    broken = app.wait_for(lambda s: s["balls_fired"] == 1 and s["bonds_broken"] > 20, timeout=120)
    frames = broken["sim_frames"]
    app.wait_for(lambda s: s["sim_frames"] >= frames + 3, timeout=120)
    app.key("v")  # stop: the file is closed
    rec = app.wait_for(lambda s: s["last_recording"])["last_recording"]
    import imageio.v2 as iio
    reader = iio.get_reader(rec["path"])
    try:
        video = [np.asarray(f) for f in reader]
    finally:
        reader.close()
    assert len(video) == rec["frames"] >= 3 and video[0].shape == (720, 1280, 3)
    # --export glb: the recording's frames (and frame 0, as it started) baked beside the video
    from app.export.read import GltfFile
    assert rec["exports"] == [str(Path(rec["path"]).with_suffix(".glb"))]
    times, pos, _ = GltfFile(rec["exports"][0]).element_poses()
    assert len(times) == rec["frames"] + 1 and np.abs(pos[-1] - pos[0]).max() > 1e-3


def test_letter_keys_zoom_and_reset_the_view_in_the_real_window(app):
    """GGUI drops digit and punctuation keys: Z, U and O are what the window gets."""
    start = app.status()["camera"]["distance_m"]
    app.key("z")
    near = app.wait_for(lambda s: s["camera"]["distance_m"] < 0.99 * start)["camera"]["distance_m"]
    app.key("o")
    assert app.wait_for(lambda s: abs(s["camera"]["distance_m"] - start) < 1e-6 * start)
    assert near < start


def test_escape_quits_cleanly(app):
    before = app.status()["last_recording"]
    app.key("v")  # a recording under way: quitting must still close it into a file
    app.wait_for(lambda s: s["recording"])
    app.xdo("key", "Escape")
    assert app.proc.wait(timeout=60) == 0
    s = app.status()
    assert s["last_recording"] is not None and s["last_recording"] != before and not s["recording"]
