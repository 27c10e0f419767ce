"""The sandbox's input handling and GUI panel (GGUI's immediate-mode widgets).

`handle_input` turns window events into `Sandbox` actions (the keys of `app.sandbox.sandbox.KEYS`);
`draw` lays out the panel on the left (status, then every action as a button, checkbox or
slider) and the help overlay. Mouse events over the panel belong to the panel, not the wall.
"""
from __future__ import annotations

import taichi as ti

from app.render.scene_draw import COLOR_MODES

ORBIT_DEG_PER_WIDTH = 180.0   # a drag across the whole window turns the view by this
KEY_ORBIT_DEG = 5.0
ZOOM_STEP = 1.15


def _pixel(box, window):
    x, y = window.get_cursor_pos()
    return (x, y), (x * box.size[0], (1.0 - y) * box.size[1])  # GGUI: y up from the bottom


def _over_panel(box, cursor) -> bool:
    from app.sandbox.sandbox import PANEL
    x, y = cursor
    px, py, pw, ph = PANEL
    return px <= x <= px + pw and py <= 1.0 - y <= py + ph


def handle_input(box, window):
    c = box.controls
    cursor, pixel = _pixel(box, window)
    shift = window.is_pressed(ti.ui.SHIFT)
    # GGUI events carry only their key: presses first, then releases (a click within one frame)
    for e in window.get_events(ti.ui.PRESS):
        _press(box, window, e.key, cursor, pixel, shift)
    released = {e.key for e in window.get_events(ti.ui.RELEASE)}
    if ti.ui.LMB in released and c.mode == "paint":
        box.end_stroke()
    if released & {ti.ui.RMB, ti.ui.MMB}:
        box._drag = None
    # drags: paint with LMB held, orbit / pan with RMB (Shift: pan) or MMB (pan)
    if c.mode == "paint" and box._stroke is not None and window.is_pressed(ti.ui.LMB):
        box.paint_at(pixel)
    if box._drag is not None:
        button, last = box._drag
        dx, dy = cursor[0] - last[0], cursor[1] - last[1]
        if dx or dy:
            if button == "pan":
                box.orbit.pan(-dx * box.size[0] / box.size[1], -dy)
            else:
                box.orbit.orbit(-dx * ORBIT_DEG_PER_WIDTH, -dy * ORBIT_DEG_PER_WIDTH * box.size[1] / box.size[0])
            box._drag = (button, cursor)


def _press(box, window, key, cursor, pixel, shift):
    c = box.controls
    if key == ti.ui.LMB:
        if _over_panel(box, cursor):
            return
        if c.mode == "fire":
            box.fire_at(pixel)
        else:
            box._stroke = []
            box.paint_at(pixel)
        return
    if key in (ti.ui.RMB, ti.ui.MMB):
        if not _over_panel(box, cursor):
            box._drag = ("pan" if shift or key == ti.ui.MMB else "orbit", cursor)
        return
    actions = {
        ti.ui.ESCAPE: lambda: setattr(box, "_running", False),
        ti.ui.SPACE: lambda: setattr(c, "paused", not c.paused),
        "n": box.single_frame, "r": box.reset,
        "f": lambda: set_mode(box, "fire"), "p": lambda: set_mode(box, "paint"),
        "b": lambda: setattr(c, "brush_hard", not c.brush_hard),
        "[": lambda: setattr(c, "brush_radius", max(0.01, c.brush_radius / 1.25)),
        "]": lambda: setattr(c, "brush_radius", min(0.5, c.brush_radius * 1.25)),
        "c": lambda: box.edit_map("clear"), "i": lambda: box.edit_map("invert"), "l": lambda: box.edit_map("fill"),
        "k": box.save_map, "m": lambda: next_colour_mode(box), "g": lambda: set_gravity(box, not c.gravity_on),
        "d": lambda: set_debris(box, not c.debris_on), "t": box.sim.play_shots, "x": box.sim.clear_balls,
        "v": box.toggle_recording, "s": lambda: setattr(box, "_screenshot_due", True),
        "h": lambda: setattr(c, "show_help", not c.show_help),
        "=": lambda: box.orbit.zoom(1 / ZOOM_STEP), "-": lambda: box.orbit.zoom(ZOOM_STEP),
        "0": box.orbit.reset,
        ti.ui.LEFT: lambda: box.orbit.orbit(KEY_ORBIT_DEG, 0.0), ti.ui.RIGHT: lambda: box.orbit.orbit(-KEY_ORBIT_DEG, 0.0),
        ti.ui.UP: lambda: box.orbit.orbit(0.0, KEY_ORBIT_DEG), ti.ui.DOWN: lambda: box.orbit.orbit(0.0, -KEY_ORBIT_DEG),
    }
    if isinstance(key, str) and len(key) == 1 and key.isdigit() and key != "0":
        maps = box.sample_maps()
        index = int(key) - 1
        if index < len(maps):
            box.load_map(maps[index])
        else:
            box.say(f"there is no map {key} in {box.maps_dir}/ ({len(maps)} maps)", error=True)
        return
    action = actions.get(key)
    if action is not None:
        action()


def set_mode(box, mode: str):
    box.controls.mode = mode
    if mode == "paint":
        box.controls.color_mode = "map"  # see the map while painting it


def next_colour_mode(box):
    modes = list(COLOR_MODES)
    box.controls.color_mode = modes[(modes.index(box.controls.color_mode) + 1) % len(modes)]


def set_gravity(box, on: bool):
    box.controls.gravity_on = on
    box.sim.set_gravity(box.scene.sim.gravity_m_s2 if on else (0.0, 0.0, 0.0))


def set_debris(box, on: bool):
    box.controls.debris_on = on
    box.sim.enable_debris(on)


# --- drawing ------------------------------------------------------------------------------------
def draw(box, gui):
    from app.sandbox.sandbox import KEYS, PANEL
    import time
    c, st, sim = box.controls, box.stats, box.sim
    with gui.sub_window("Shatterbox", *PANEL) as w:
        w.text(f"t = {sim.time_s:.3f} s   {st.fps:.0f} fps   x{st.real_time_factor:.3f} real time")
        w.text(f"{sim.model.n_elements} elements, {sim.model.n_bonds} bonds")
        w.text(f"bonds broken {st.bonds_broken}   fragments {st.fragments}   H = {sim.grouping.top_level}")
        iou = "-" if st.shape_iou is None else f"{st.shape_iou:.3f}"
        rec = f"   REC {box.recorder[0].count} frames" if box.recorder is not None else ""
        w.text(f"shape IoU {iou}{rec}")
        for m in box.messages:
            if m.until > time.time():
                w.text(("! " if m.error else "") + m.text[:70])
        w.text("-- simulation")
        c.paused = w.checkbox("paused (Space)", c.paused)
        if w.button("one frame (N)"):
            box.single_frame()
        if w.button("reset wall (R)"):
            box.reset()
        c.speed = w.slider_float("speed x real time", c.speed, 0.01, 1.0)
        # more stepping per window frame: faster simulation, fewer window frames (software Vulkan
        # spends ~0.15 s drawing the 2048-cell wall at 1280 x 720)
        c.step_budget_s = w.slider_float("stepping s / frame", c.step_budget_s, 0.01, 1.0)
        c.step_share = w.slider_float("stepping share", c.step_share, 0.0, 0.9)
        on = w.checkbox("gravity (G)", c.gravity_on)
        if on != c.gravity_on:
            set_gravity(box, on)
        on = w.checkbox("fine debris (D)", c.debris_on)
        if on != c.debris_on:
            set_debris(box, on)
        w.text("-- shoot")
        if w.checkbox("fire mode: click the wall (F)", c.mode == "fire"):
            set_mode(box, "fire") if c.mode != "fire" else None
        c.ball_radius_m = w.slider_float("ball radius m", c.ball_radius_m, 0.02, 0.2)
        c.ball_density_kg_m3 = w.slider_float("density kg/m3", c.ball_density_kg_m3, 500.0, 20000.0)
        c.ball_speed_m_s = w.slider_float("speed m/s", c.ball_speed_m_s, 1.0, 60.0)
        if w.button("scripted shots (T)"):
            box.sim.play_shots()
        if w.button("clear balls (X)"):
            box.sim.clear_balls()
        w.text("-- brittleness map")
        if w.checkbox("paint mode: drag on the wall (P)", c.mode == "paint"):
            set_mode(box, "paint") if c.mode != "paint" else None
        c.brush_hard = w.checkbox("brush paints hard (B)", c.brush_hard)
        c.brush_radius = w.slider_float("brush radius", c.brush_radius, 0.01, 0.5)
        c.brush_softness = w.slider_float("soft edge", c.brush_softness, 0.0, 1.0)
        for label, action in (("clear (C)", "clear"), ("invert (I)", "invert"), ("fill (L)", "fill")):
            if w.button(label):
                box.edit_map(action)
        if w.button("save map PNG (K)"):
            box.save_map()
        for i, path in enumerate(box.sample_maps()[:9]):
            if w.button(f"{i + 1}: {path.stem}"):
                box.load_map(path)
        fr = box.scene.fracture
        p0 = w.slider_float("p0 (hardest)", fr.p0, 0.01, 10.0)
        ph = w.slider_float("pH (most brittle)", fr.pH, 1e-4, 1.0)
        n = w.slider_float("n", fr.n, 0.001, 60.0)
        if any(abs(a - b) > 1e-5 * abs(b) for a, b in ((p0, fr.p0), (ph, fr.pH), (n, fr.n))):  # not f32 round-off
            box.regroup("sliders", p0=p0, pH=ph, n=n)
        w.text("-- view")
        if w.button(f"colour: {c.color_mode} (M)"):
            next_colour_mode(box)
        for label, action in (("zoom in (=)", lambda: box.orbit.zoom(1 / ZOOM_STEP)),
                              ("zoom out (-)", lambda: box.orbit.zoom(ZOOM_STEP)),
                              ("orbit left (<-)", lambda: box.orbit.orbit(KEY_ORBIT_DEG * 3, 0.0)),
                              ("orbit right (->)", lambda: box.orbit.orbit(-KEY_ORBIT_DEG * 3, 0.0)),
                              ("look from above (up)", lambda: box.orbit.orbit(0.0, KEY_ORBIT_DEG * 3)),
                              ("look from below (down)", lambda: box.orbit.orbit(0.0, -KEY_ORBIT_DEG * 3)),
                              ("reset view (0)", box.orbit.reset)):
            if w.button(label):
                action()
        if w.button("stop recording (V)" if box.recorder is not None else "record MP4 (V)"):
            box.toggle_recording()
        if w.button("screenshot (S)"):
            box._screenshot_due = True
        if w.button("help (H)"):
            c.show_help = not c.show_help
    if c.show_help:
        with gui.sub_window("Keys and mouse", 0.3, 0.05, 0.5, 0.8) as h:
            for key, what in KEYS:
                h.text(f"{key:>16}   {what}")
