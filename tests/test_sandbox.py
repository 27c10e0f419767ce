"""The sandbox's actions without a window: fire along the camera ray, paint and regroup without
moving any element, map edits and loading, bad input kept as on-screen messages."""
import numpy as np
import pytest
from conftest import SCENES

from sim import load_scene


@pytest.fixture(scope="module")
def box(tmp_path_factory):
    from app.sandbox.sandbox import Sandbox
    out = tmp_path_factory.mktemp("sandbox")
    return Sandbox(load_scene(SCENES / "app_wall.toml"), size=(640, 360), out_dir=out, paused=True,
                   autosave=out / "autosave.png")


def centre_pixel(box):
    md = box.sim.model
    face = np.array([0.5 * (md.box_lo[0] + md.box_hi[0]), 0.5 * (md.box_lo[1] + md.box_hi[1]), md.box_hi[2]])
    return box.orbit.camera().project([face], box.size)[0], face


def test_fire_aims_the_ball_at_the_point_clicked(box):
    pixel, face = centre_pixel(box)
    slot = box.fire_at(pixel)
    st = box.sim.state
    start, vel = st.ball_pos.to_numpy()[slot], st.ball_vel.to_numpy()[slot]
    c = box.controls
    assert np.linalg.norm(vel) == pytest.approx(c.ball_speed_m_s, rel=1e-5)
    # the ball starts on the line to the point clicked, ball_start_m + radius in front of it
    to_face = face - start
    assert np.linalg.norm(np.cross(to_face, vel)) / np.linalg.norm(vel) == pytest.approx(0.0, abs=1e-5)
    assert np.linalg.norm(to_face) == pytest.approx(c.ball_start_m + c.ball_radius_m, rel=1e-5)
    assert st.ball_radius.to_numpy()[slot] == pytest.approx(c.ball_radius_m)
    box.sim.clear_balls()
    assert not st.ball_active.to_numpy().any()


def test_a_stroke_regroups_without_moving_any_element(box):
    pos0 = box.sim.state.elem_pos.to_numpy().copy()
    levels0 = box.sim.state.bond_level.to_numpy().copy()
    regroups = box.regroups
    pixel, _ = centre_pixel(box)
    box.controls.brush_radius = 0.2
    box._stroke = []
    assert box.paint_at(pixel) and box.paint_at(pixel + np.array([40.0, 0.0]))
    box.end_stroke()
    assert box.regroups == regroups + 1 and box.canvas.version > 0
    g = box.sim.grouping
    assert g.strategy == "hierarchical" and g.hard_elements.sum() > 5
    assert not np.array_equal(box.sim.state.bond_level.to_numpy(), levels0)
    np.testing.assert_array_equal(box.sim.state.elem_pos.to_numpy(), pos0)
    assert box.autosave_path.exists()


def test_map_edits_and_a_bad_map_keep_the_app_going(box, tmp_path):
    box.edit_map("fill")
    assert box.sim.grouping.hard_elements.all()
    box.edit_map("invert")
    assert not box.sim.grouping.hard_elements.any()
    bad = tmp_path / "not_an_image.png"
    bad.write_text("hello")
    assert not box.load_map(bad)
    assert box.messages[-1].error and "not_an_image.png" in box.messages[-1].text
    assert not box.load_map(tmp_path / "missing.png")
    assert box.messages[-1].error


def test_sliders_regroup_in_place(box):
    pos0 = box.sim.state.elem_pos.to_numpy().copy()
    before = box.sim.state.bond_strength.to_numpy().copy()
    box.edit_map("clear")
    box.regroup("sliders", n=0.5)
    assert box.scene.fracture.n == 0.5
    assert not np.array_equal(box.sim.state.bond_strength.to_numpy(), before)
    np.testing.assert_array_equal(box.sim.state.elem_pos.to_numpy(), pos0)


def test_single_frame_and_reset(box):
    box.single_frame()
    assert box.sim.frames_done == 1 and box.sim.time_s == pytest.approx(1 / 60, rel=1e-5)
    box.reset()
    assert box.sim.time_s == 0.0


def test_unwritable_recordings_folder_is_a_message(box, tmp_path):
    blocked = tmp_path / "file"
    blocked.write_text("not a folder")
    out = box.out_dir
    box.out_dir = blocked / "sub"
    try:
        box.toggle_recording()
        assert box.recorder is None and box.messages[-1].error
        box.save_map()
        assert box.messages[-1].error
    finally:
        box.out_dir = out


def test_slow_drawing_gets_the_stepping_its_share(box):
    c = box.controls
    c.paused, c.speed = False, 1.0
    box.step_time_s = 1e-3  # pretend: a step takes 1 ms ...
    calls = []
    box._step = lambda n: calls.append(n)
    for _ in range(40):  # ... and each window frame draws for 0.4 s
        box.advance(0.4)
    # 0.4 s of drawing at a third of the frame: 0.2 s of stepping, 200 steps (60 ms alone: 60)
    assert calls[-1] == pytest.approx(200, rel=0.05)
    c.step_share = 0.0
    box.advance(0.4)
    assert calls[-1] == 60
    c.step_share, c.paused = 0.33, True
    del box._step
