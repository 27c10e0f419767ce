"""The sandbox's actions without a window: fire along the camera ray, paint and regroup without
moving any element, map edits and loading, bad input kept as on-screen messages; the one action
table drives the keys, the panel's widgets and the help, and the panel keeps to public methods."""
import ast
from pathlib import Path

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


def test_a_shot_too_fast_for_the_step_is_a_message_not_a_crash(box):
    pixel, _ = centre_pixel(box)
    c = box.controls
    speed, fired = c.ball_speed_m_s, box.balls_fired
    c.ball_speed_m_s = 1e4  # would tunnel at the built step (sim/build/travel.py)
    try:
        assert box.fire_at(pixel) == -1
    finally:
        c.ball_speed_m_s = speed
    assert box.balls_fired == fired and not box.sim.state.ball_active.to_numpy().any()
    assert box.messages[-1].error and "fire at most" in box.messages[-1].text
    assert box.fire_at(pixel) >= 0  # the slider's own speeds still fire
    box.sim.clear_balls()


def test_a_stroke_regroups_without_moving_any_element(box):
    pos0 = box.sim.state.elem_pos.to_numpy().copy()
    levels0 = box.sim.grouping.levels.copy()
    regroups = box.regroups
    pixel, _ = centre_pixel(box)
    box.controls.brush_radius = 0.2
    box.set_mode("paint")
    box.press_wall(pixel)  # the first dab
    assert box.painting and box.paint_at(pixel + np.array([40.0, 0.0]))
    box.end_stroke()
    box.set_mode("fire")
    assert box.regroups == regroups + 1 and box.canvas.version > 0 and not box.painting
    g = box.sim.grouping
    assert g.strategy == "hierarchical" and g.hard_elements.sum() > 5
    assert not np.array_equal(g.levels, levels0)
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


def test_next_map_key_cycles_through_the_maps_folder(box, tmp_path):
    from PIL import Image
    maps = tmp_path / "maps"
    maps.mkdir()
    for name, value in (("a_hard.png", 0), ("b_brittle.png", 255)):
        Image.new("L", (16, 16), value).save(maps / name)
    box.maps_dir, box._next_map = maps, -1
    hard = []
    for _ in range(3):
        box.load_next_sample_map()
        hard.append(bool(box.sim.grouping.hard_elements.all()))
    assert hard == [True, False, True]  # a, b, then a again
    box.maps_dir = tmp_path / "none"
    box.load_next_sample_map()
    assert box.messages[-1].error and "no maps" in box.messages[-1].text


def test_sliders_regroup_in_place(box):
    pos0 = box.sim.state.elem_pos.to_numpy().copy()
    box.edit_map("clear")
    before = box.sim.grouping.strength.copy()
    scene_n = box.scene.fracture.n
    regroups = box.regroups
    box.set_fracture(n=box.fracture_settings.n * (1 + 1e-7))  # f32 round-off of a slider: no regroup
    assert box.regroups == regroups
    box.set_fracture(n=0.5)
    assert box.fracture_settings.n == 0.5 and box.regroups == regroups + 1
    assert box.scene.fracture.n == scene_n  # the scene is the description it started from, never written
    assert not np.array_equal(box.sim.grouping.strength, before)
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


# --- one table for keys, buttons and help --------------------------------------------------------
class Calls:
    """Stands in for a Sandbox: records each method called and its arguments."""

    def __init__(self):
        self.calls = []

    def __getattr__(self, name):
        return lambda *args: self.calls.append((name, args))


def test_every_key_runs_its_table_action_and_the_help_lists_it():
    import taichi as ti
    from app.sandbox.actions import ACTIONS, BY_KEY, help_lines, help_text, run_key
    from app.sandbox.sandbox import KEYS, Sandbox
    keys = [k for a in ACTIONS for k in (*a.keys, *a.aliases)]
    assert len(keys) == len(set(keys)) == len(BY_KEY), "a key belongs to one action"
    ggui_names = {v for n, v in vars(ti.ui).items() if n.isupper() and isinstance(v, str)}
    help_keys = [k for k, _ in help_lines()]
    for a in ACTIONS:
        assert callable(getattr(Sandbox, a.method, None)), f"{a.label}: Sandbox has no method {a.method}"
        assert a.key_name in help_keys and a.key_name in help_text()
        for i, key in enumerate(a.keys):
            assert len(key) == 1 or key in ggui_names, f"{key!r} is not a GGUI key name"
            box = Calls()
            assert run_key(box, key)
            assert box.calls == [(a.method, (*a.args, i) if len(a.keys) > 1 else a.args)]
        for alias in a.aliases:  # a letter runs it as its first key does
            box = Calls()
            assert run_key(box, alias) and box.calls == [(a.method, (*a.args, 0) if len(a.keys) > 1 else a.args)]
    # GGUI delivers no digit or punctuation keys: each action on one has a letter too
    for a in ACTIONS:
        if any(len(k) == 1 and not k.isalpha() and k != " " for k in a.keys):
            assert a.aliases and all(k.isalpha() and len(k) == 1 for k in a.aliases) or a.method == "load_sample_map"
    assert "j" in BY_KEY and BY_KEY["j"].method == "load_next_sample_map"
    assert not run_key(Calls(), "w") and KEYS == help_lines()
    # the keys the app window tests and the tour press (xdotool names, as GGUI reports them)
    for key in ("s", "p", "f", "v", "m", " ", "]", "Escape"):
        assert key in BY_KEY


class FakeGui:
    """GGUI's immediate-mode widgets, recorded; `click` names the widget labels that report a click."""

    def __init__(self, click=()):
        self.click, self.widgets, self.texts = set(click), [], []

    def sub_window(self, name, x, y, w, h):
        import contextlib
        return contextlib.nullcontext(self)

    def text(self, line):
        self.texts.append(line)

    def button(self, label):
        self.widgets.append(("button", label))
        return label in self.click

    def checkbox(self, label, on):
        self.widgets.append(("checkbox", label))
        return (not on) if label in self.click else on

    def slider_float(self, label, value, lo, hi):
        self.widgets.append(("slider", label))
        return value


def test_the_panel_draws_every_table_widget_and_clicks_run_them(box, tmp_path):
    from app.sandbox import panel
    from app.sandbox.actions import ACTIONS, help_lines
    (tmp_path / "arch.png").write_bytes(b"")  # only listed, never loaded
    maps_dir, box.maps_dir = box.maps_dir, tmp_path
    try:
        gui = FakeGui()
        panel.draw(box, gui)
    finally:
        box.maps_dir = maps_dir
    table = {(a.widget, a.widget_label) for a in ACTIONS if a.widget}
    drawn = {w for w in gui.widgets if w[0] != "slider"}
    assert drawn - table == {("button", "1: arch")}  # every other button and checkbox is a row of the table
    assert table <= drawn
    distance, paused = box.orbit.distance_m, box.controls.paused
    panel.draw(box, FakeGui(click={"zoom in (Z or =)", "paused (Space)"}))
    assert box.orbit.distance_m < distance and box.controls.paused != paused
    box.toggle_pause()
    box.reset_view()
    box.toggle_help()
    gui = FakeGui()
    panel.draw(box, gui)
    box.toggle_help()
    for key, what in help_lines():
        assert any(key in line and what in line for line in gui.texts), f"the help overlay misses {key}"


def test_the_panel_keeps_to_the_sandbox_s_public_methods():
    source = Path(__file__).resolve().parents[1] / "app" / "sandbox" / "panel.py"
    tree = ast.parse(source.read_text())
    private = [f"line {n.lineno}: .{n.attr}" for n in ast.walk(tree)
               if isinstance(n, ast.Attribute) and n.attr.startswith("_")]
    assert not private, f"panel.py reaches into private attributes: {private}"
    imported = [n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)]
    imported += [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
    assert not [m for m in imported if m and m.startswith("app.sandbox.sandbox")]
    assert not any(isinstance(n, ast.ImportFrom) and n.module == "app.sandbox" and
                   any(a.name == "sandbox" for a in n.names) for n in ast.walk(tree))
