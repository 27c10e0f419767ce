"""The sandbox's input handling and GUI panel (GGUI's immediate-mode widgets).

`handle_input` turns window events into Sandbox calls: keys through the action table
(`app.sandbox.actions.run_key`), the mouse into firing, painting and camera drags. `draw` lays out
the panel on the left (status, then per section the widget of every action the table puts there
and the section's sliders) and the help overlay. Mouse events over the panel belong to the panel,
not the wall. Only the Sandbox's public methods and its `controls` are used here, never its
private fields (tests/test_sandbox.py checks), and this module does not import the sandbox.
"""
from __future__ import annotations

import time

import taichi as ti

from app.sandbox.actions import BY_KEY, SECTIONS, help_lines, in_section, run_key

PANEL = (0.0, 0.0, 0.27, 1.0)           # the panel's rectangle in window fractions (x, y from the top, w, h)
HELP_WINDOW = (0.29, 0.03, 0.66, 0.94)   # wide enough for the longest help line at 1280 px
LOAD_MAP = BY_KEY["1"]                  # the numbered maps' action: the panel gives each map found a button

# (section, label, Controls attribute, lo, hi): plain values without a key
SLIDERS = (
    ("simulation", "speed x real time", "speed", 0.01, 1.0),
    # more stepping per window frame: faster simulation, fewer window frames (software Vulkan
    # spends ~0.15 s drawing the 2048-cell wall at 1280 x 720)
    ("simulation", "stepping s / frame", "step_budget_s", 0.01, 1.0),
    ("simulation", "stepping share", "step_share", 0.0, 0.9),
    ("shoot", "ball radius m", "ball_radius_m", 0.02, 0.2),
    ("shoot", "density kg/m3", "ball_density_kg_m3", 500.0, 20000.0),
    ("shoot", "speed m/s", "ball_speed_m_s", 1.0, 60.0),
    ("brittleness map", "brush radius", "brush_radius", 0.01, 0.5),
    ("brittleness map", "soft edge", "brush_softness", 0.0, 1.0),
)
# (label, FractureSpec field, lo, hi): moving one regroups in place
FRACTURE_SLIDERS = (("p0 (hardest)", "p0", 0.01, 10.0), ("pH (most brittle)", "pH", 1e-4, 1.0),
                    ("n", "n", 0.001, 60.0))


def over_panel(cursor) -> bool:
    """Whether a cursor position (window fractions, y up from the bottom, as GGUI gives it) is on the panel."""
    x, y = cursor
    px, py, pw, ph = PANEL
    return px <= x <= px + pw and py <= 1.0 - y <= py + ph


def handle_input(box, window):
    x, y = window.get_cursor_pos()
    cursor, pixel = (x, y), (x * box.size[0], (1.0 - y) * box.size[1])  # GGUI: y up from the bottom
    shift = window.is_pressed(ti.ui.SHIFT)
    # GGUI events carry only their key: presses first, then releases (a click within one frame)
    for e in window.get_events(ti.ui.PRESS):
        if e.key == ti.ui.LMB:
            if not over_panel(cursor):
                box.press_wall(pixel)
        elif e.key in (ti.ui.RMB, ti.ui.MMB):
            if not over_panel(cursor):
                box.begin_drag("pan" if shift or e.key == ti.ui.MMB else "orbit", cursor)
        else:
            run_key(box, e.key)
    released = {e.key for e in window.get_events(ti.ui.RELEASE)}
    if ti.ui.LMB in released:
        box.end_stroke()
    if released & {ti.ui.RMB, ti.ui.MMB}:
        box.end_drag()
    # drags: paint with LMB held, orbit / pan with RMB (Shift: pan) or MMB (pan)
    if box.painting and window.is_pressed(ti.ui.LMB):
        box.paint_at(pixel)
    box.drag_to(cursor)


# --- drawing ------------------------------------------------------------------------------------
def status_lines(box) -> list[str]:
    c, st, sim = box.controls, box.stats, box.sim
    iou = "-" if st.shape_iou is None else f"{st.shape_iou:.3f}"
    rec = "" if box.recorded_frames is None else f"   REC {box.recorded_frames} frames"
    lines = [f"t = {sim.time_s:.3f} s   {st.fps:.0f} fps   x{st.real_time_factor:.3f} real time",
             f"{sim.model.n_elements} elements, {sim.model.n_bonds} bonds",
             f"bonds broken {st.bonds_broken}   fragments {st.fragments}   H = {sim.grouping.top_level}",
             f"shape IoU {iou}{rec}",
             f"{c.mode} mode   colour: {c.color_mode}"]
    return lines + [("! " if m.error else "") + m.text[:70] for m in box.messages if m.until > time.time()]


def draw(box, gui):
    c = box.controls
    with gui.sub_window("Shatterbox", *PANEL) as w:
        for line in status_lines(box):
            w.text(line)
        for section in SECTIONS:
            w.text(f"-- {section}")
            for action in in_section(section):
                _widget(w, box, action)
            for where, label, name, lo, hi in SLIDERS:
                if where == section:
                    setattr(c, name, w.slider_float(label, getattr(c, name), lo, hi))
            if section == "brittleness map":
                _maps(w, box)
    if c.show_help:
        with gui.sub_window("Keys and mouse", *HELP_WINDOW) as h:
            for key, what in help_lines():
                h.text(f"{key:>16}   {what}")


def _widget(w, box, action):
    if action.widget == "button":
        if w.button(action.widget_label):
            action.run(box, clicked=True)
    else:
        on = bool(getattr(box.controls, action.checked))
        if w.checkbox(action.widget_label, on) != on:
            action.run(box, clicked=True)


def _maps(w, box):
    """A button per map of the maps folder (the numbered keys' maps), then the fracture sliders."""
    for key, path in zip(LOAD_MAP.keys, box.sample_maps()):
        if w.button(f"{key}: {path.stem}"):
            LOAD_MAP.run(box, key)
    fr = box.fracture_settings
    box.set_fracture(**{name: w.slider_float(label, getattr(fr, name), lo, hi)
                        for label, name, lo, hi in FRACTURE_SLIDERS})
