"""The sandbox's actions in one table: key, label, the Sandbox method it runs, its panel widget.

`ACTIONS` drives everything a user can trigger: the key handling (`run_key`), the panel's
buttons and checkboxes (app/sandbox/panel.py draws one per action with a widget, labelled
`widget_label`) and the help (`help_lines`: the H overlay and `shatterbox app --help`). A key
therefore cannot exist without its help line, nor a button without its key.

Key names are GGUI's, which are plain strings (`ti.ui.SPACE` is " ", `ti.ui.LEFT` is "Left"). GGUI
(Taichi 1.7) delivers no key events for digits or punctuation (checked: xdotool keys 1, 5, 0, =, -,
[ and ] under Xvfb reach no `get_events`, z and a do), so every action on such a key also has a
letter (`aliases`) that does reach the app. A Sandbox method is named, not imported: this module needs neither Taichi nor the sandbox, so the
command line can print the help.
"""
from __future__ import annotations

from dataclasses import dataclass

ORBIT_STEP_DEG = 5.0   # one arrow key press turns the view by this (a held key repeats)
BUTTON_ORBIT_STEPS = 3  # ... and a click on an orbit button by three times as much: a click does not repeat
ZOOM_STEP = 1.15       # distance factor per zoom press

SECTIONS = ("simulation", "shoot", "brittleness map", "view")   # the panel's order

# the mouse is not an action (it needs the cursor), but the help lists it too
MOUSE_HELP = (
    ("LMB", "fire mode: shoot a ball from the camera at the point clicked; paint mode: paint the map"),
    ("RMB drag", "orbit the camera"),
    ("Shift + RMB drag", "pan the camera (MMB drag too)"),
)

KEY_NAMES = {" ": "Space", "Escape": "Esc", "Left": "<-", "Right": "->", "Up": "up", "Down": "down"}


@dataclass(frozen=True)
class Action:
    keys: tuple            # GGUI key names that run it
    label: str             # the widget's text (and the help's, unless `help` says more)
    method: str            # the Sandbox method it calls ...
    args: tuple = ()       # ... with these arguments; an action of several keys also gets the key's index
    widget: str = ""       # "button", "checkbox" or "" (keys only)
    section: str = "view"  # where on the panel the widget goes (one of SECTIONS)
    checked: str = ""      # checkbox: the `Controls` attribute it shows ticked
    help: str = ""         # the help line, where the label alone is too terse
    button_args: tuple | None = None   # a click's own arguments, where a click should do more than a key press
    aliases: tuple = ()    # letters that run it as its first key does (GGUI drops digit and punctuation keys)

    @property
    def key_name(self) -> str:
        """How the help and the labels write the keys: "Space", "N", "1-9", "Z or =" (a letter first)."""
        names = [KEY_NAMES.get(k, k.upper()) for k in self.keys]
        own = names[0] if len(names) == 1 else f"{names[0]}-{names[-1]}"
        return " or ".join([a.upper() for a in self.aliases] + [own])

    @property
    def widget_label(self) -> str:
        return f"{self.label} ({self.key_name})"

    def run(self, box, key: str | None = None, clicked: bool = False):
        """Call the action's Sandbox method on `box` (for `key`, or for a click on its widget)."""
        args = self.button_args if clicked and self.button_args is not None else self.args
        if len(self.keys) > 1:
            args = (*args, self.keys.index(key) if key in self.keys else 0)
        return getattr(box, self.method)(*args)


def _turn(label: str, yaw: float, pitch: float, key: str) -> Action:
    step, click = ORBIT_STEP_DEG, ORBIT_STEP_DEG * BUTTON_ORBIT_STEPS
    return Action((key,), label, "turn_view", (yaw * step, pitch * step), "button", "view",
                  button_args=(yaw * click, pitch * click))


ACTIONS = (
    # the simulation
    Action((" ",), "paused", "toggle_pause", widget="checkbox", section="simulation", checked="paused",
           help="play / pause"),
    Action(("n",), "one frame", "single_frame", widget="button", section="simulation",
           help="one simulated frame (while paused)"),
    Action(("r",), "reset wall", "reset", widget="button", section="simulation",
           help="reset to the initial wall (the map is kept)"),
    Action(("g",), "gravity", "toggle_gravity", widget="checkbox", section="simulation", checked="gravity_on",
           help="gravity on / off"),
    Action(("d",), "fine debris", "toggle_debris", widget="checkbox", section="simulation", checked="debris_on",
           help="fine debris on / off"),
    # shooting
    Action(("f",), "fire mode: click the wall", "set_mode", ("fire",), "checkbox", "shoot", checked="fire_mode",
           help="fire mode: LMB shoots a ball"),
    Action(("t",), "scripted shots", "play_shots", widget="button", section="shoot",
           help="play the scene's scripted shots"),
    Action(("x",), "clear balls", "clear_balls", widget="button", section="shoot", help="clear all balls"),
    # the brittleness map
    Action(("p",), "paint mode: drag on the wall", "set_mode", ("paint",), "checkbox", "brittleness map",
           checked="paint_mode", help="paint mode: LMB drag paints the map"),
    Action(("b",), "brush paints hard", "toggle_brush", widget="checkbox", section="brittleness map",
           checked="brush_hard", help="brush: hard / brittle"),
    Action(("[",), "brush smaller", "resize_brush", (1 / 1.25,), aliases=("q",)),
    Action(("]",), "brush larger", "resize_brush", (1.25,), aliases=("e",)),
    Action(("c",), "clear", "edit_map", ("clear",), "button", "brittleness map", help="map: clear (all brittle)"),
    Action(("i",), "invert", "edit_map", ("invert",), "button", "brittleness map", help="map: invert"),
    Action(("l",), "fill", "edit_map", ("fill",), "button", "brittleness map", help="map: fill (all hard)"),
    # the panel lists the maps found as buttons of their own (their names are only known at run time)
    Action(tuple("123456789"), "load map", "load_sample_map", help="load the n-th map of maps/"),
    Action(("j",), "next map of maps/", "load_next_sample_map", help="load the next map of maps/ (after the last: the first)"),
    Action(("k",), "save map PNG", "save_map", widget="button", section="brittleness map",
           help="save the painted map as a PNG in recordings/"),
    # the view
    Action(("m",), "next colour mode", "next_colour_mode", widget="button"),
    Action(("=",), "zoom in", "zoom", (1 / ZOOM_STEP,), "button", aliases=("z",)),
    Action(("-",), "zoom out", "zoom", (ZOOM_STEP,), "button", aliases=("u",)),
    _turn("orbit left", 1.0, 0.0, "Left"),
    _turn("orbit right", -1.0, 0.0, "Right"),
    _turn("look from above", 0.0, 1.0, "Up"),
    _turn("look from below", 0.0, -1.0, "Down"),
    Action(("0",), "reset view", "reset_view", widget="button", aliases=("o",)),
    Action(("v",), "record MP4 / stop", "toggle_recording", widget="button",
           help="start / stop recording an MP4 into recordings/"),
    Action(("s",), "screenshot", "request_screenshot", widget="button", help="screenshot into recordings/"),
    Action(("h",), "help", "toggle_help", widget="checkbox", checked="show_help", help="this help"),
    Action(("Escape",), "quit", "quit"),
)

BY_KEY = {key: action for action in ACTIONS for key in (*action.keys, *action.aliases)}   # tests check no key is used twice


def run_key(box, key) -> bool:
    """Run the action of a pressed key on `box`; False for a key no action has."""
    action = BY_KEY.get(key) if isinstance(key, str) else None
    if action is None:
        return False
    action.run(box, key)
    return True


def in_section(section: str) -> list[Action]:
    """The actions with a widget in a panel section, in table order."""
    return [a for a in ACTIONS if a.widget and a.section == section]


def help_lines() -> list[tuple[str, str]]:
    """(keys, what they do) for the mouse and every action: what the H overlay and --help show."""
    return [*MOUSE_HELP, *((a.key_name, a.help or a.label) for a in ACTIONS)]


def help_text() -> str:
    width = max(len(k) for k, _ in help_lines())
    return "\n".join(f"  {k:>{width}}   {what}" for k, what in help_lines())


KEYS = help_lines()  # the help as a list, under the name earlier code and docs used
