"""`shatterbox app`: the interactive sandbox in a Taichi GGUI window.

Paint which part of the wall must survive, regroup the bonds instantly (no element moves), fire
balls at it, watch it break, record it. `Sandbox` owns one Simulation, the window, a paintable
map (`app.sandbox.painting.MapCanvas`), an orbit camera (`app.render.orbit.OrbitCamera`) and the recorder; its
`Controls` are plain Python values the user changes, which reach the simulation only through its
API (regroup, fire, set_gravity, enable_debris), never as globals read by kernels. The scene is
only read: what changes at run time (fracture settings, debris) is asked of the simulation.

The loop, once per window frame: handle input -> step the simulation for at most
`Controls.step_budget_s` of wall time (and no faster than `speed` x real time) -> draw the wall,
the panel and the status -> show. A recording renders, in a second hidden window at its own size,
every completed simulated frame, so the video runs at the scene's frame rate whatever the
window's. Every key and button is a row of `app.sandbox.actions.ACTIONS`, which names the public
Sandbox method it calls; the panel (`app/sandbox/panel.py`) draws them and the help (press H).
"""
from __future__ import annotations

import hashlib
import json
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sim.scene import SceneError
from sim.simulation import SimulationDiverged

from app.render.colours import COLOR_MODES
from app.sandbox import panel
from app.sandbox.actions import KEYS  # noqa: F401  (the help as (key, what) pairs, under its old name)

ORBIT_DEG_PER_WIDTH = 180.0   # a drag across the whole window turns the view by this


@dataclass
class Controls:
    """What the user sets. SI units; brush sizes are fractions of the wall width."""
    paused: bool = False
    speed: float = 1.0                 # aimed-at simulated seconds per wall-clock second (capped by the CPU)
    step_budget_s: float = 0.06        # wall time spent stepping per window frame (keeps the window responsive)
    step_share: float = 0.33           # ... or at least this share of the frame, when drawing is slow (software Vulkan)
    mode: str = "fire"                 # fire | paint
    brush_radius: float = 0.06         # fraction of the wall width
    brush_softness: float = 0.5        # 0: hard edge, 1: all falloff
    brush_hard: bool = True            # paint hard (survives) or brittle
    ball_radius_m: float = 0.08
    ball_density_kg_m3: float = 7800.0
    ball_speed_m_s: float = 15.0
    ball_start_m: float = 0.35         # a shot starts this far in front of the point clicked, on the camera ray
    color_mode: str = "material"
    gravity_on: bool = True
    debris_on: bool = False
    show_help: bool = False

    # the mode checkboxes show these
    @property
    def fire_mode(self) -> bool:
        return self.mode == "fire"

    @property
    def paint_mode(self) -> bool:
        return self.mode == "paint"


@dataclass
class Message:
    text: str
    until: float
    error: bool = False


@dataclass
class Stats:
    """What the status lines show; refreshed a few times a second (fragments cost a graph search)."""
    bonds_broken: int = 0
    fragments: int = 0
    shape_iou: float | None = None
    fps: float = 0.0
    real_time_factor: float = 0.0
    updated: float = 0.0
    history: list = field(default_factory=list)


class Sandbox:
    def __init__(self, scene, size=(1280, 720), record_size=(1280, 720), out_dir="recordings", paused=False,
                 status_file=None, autosave="recordings/painted_map.png", maps_dir="maps", exports=()):
        from sim.simulation import Simulation
        from app.render.orbit import OrbitCamera
        from app.sandbox.painting import MapCanvas
        from app.render.scene_draw import Camera
        from app.render.viewers import WindowViewer

        self.sim = Simulation.from_scene(scene, with_cells=True)
        self.scene = self.sim.scene  # as built: an automatic time step is resolved
        md = self.sim.model
        if md.box_lo is None:
            raise SceneError("the app needs a wall scene ([wall]): explicit elements have no face to paint",
                             scene.name, "wall")
        self.controls = Controls(paused=paused, debris_on=self.sim.debris_enabled)
        self.size, self.record_size = tuple(size), tuple(record_size)
        self.out_dir = Path(out_dir)
        self.maps_dir = Path(maps_dir)
        self.status_file = Path(status_file) if status_file else None
        self.autosave_path = Path(autosave) if autosave else None
        self.viewer = WindowViewer(size=self.size, title=f"Shatterbox - {scene.name}")
        self.orbit = OrbitCamera.from_camera(Camera.for_model(md, aspect=self.size[0] / self.size[1]))
        # frame the wall in the part of the window right of the panel: back off so it fits the
        # narrower view, then move the eye left so the wall sits in the middle of what is free
        free = 1.0 - panel.PANEL[2]
        self.orbit.zoom(1.0 / free ** 0.8)
        self.orbit.pan(-0.5 * panel.PANEL[2] * self.size[0] / self.size[1], 0.0)
        self.orbit = OrbitCamera.from_camera(self.orbit.camera())  # "reset view" comes back here
        self.viewer.camera = self.orbit.camera()
        wall_w, wall_h = (md.box_hi - md.box_lo)[:2]
        self.canvas = (MapCanvas.from_map(self.sim.map, aspect=wall_w / wall_h) if self.sim.map is not None
                       else MapCanvas(256, max(1, round(256 * wall_h / wall_w)), aspect=wall_w / wall_h))
        self.messages: list[Message] = []
        self.stats = Stats()
        self.steps_in_frame = 0
        self.step_time_s = 1e-3            # running estimate of one step's wall time
        self.draw_time_s = 0.0             # running estimate of a window frame's wall time besides stepping
        self._frame_step_s = 0.0           # wall time this window frame spent stepping
        self.regroups = 0
        self.balls_fired = 0
        self.recorder = None
        self.exports = tuple(e.lower().lstrip(".") for e in exports)  # each recording also bakes these files
        self._export_log = None
        self._next_map = -1                # the last map of maps/ loaded by J
        self._record_viewer = None
        self.last_recording = None
        self.last_screenshot = None
        self.frame_count = 0
        self._stroke = None                # uv points of the stroke being painted
        self._drag = None                  # ("orbit" | "pan", last cursor) of a camera drag
        self._screenshot_due = False
        self._status_written = 0.0
        self._running = True
        for warning in self.sim.warnings:  # e.g. a wall too tall to stand: shown, the app runs on
            self.say(warning, seconds=20.0)

    # --- messages ---------------------------------------------------------------------------------
    def say(self, text: str, error: bool = False, seconds: float = 6.0):
        self.messages = [m for m in self.messages if m.until > time.time()][-4:]
        self.messages.append(Message(text, time.time() + seconds, error))
        print(f"shatterbox app: {'error: ' if error else ''}{text}", file=sys.stderr)

    # --- simulation -------------------------------------------------------------------------------
    def advance(self, wall_dt: float):
        """Step towards the next frame boundary within the wall-time budget and the speed cap.

        `wall_dt` is the last window frame's wall time. The budget is step_budget_s, or step_share
        of the frame when drawing takes long: at 1280 x 720 on software Vulkan the wall takes
        ~0.15-0.25 s to draw, and a fixed 60 ms left the simulation ~20 % of the time."""
        c = self.controls
        self.draw_time_s = 0.8 * self.draw_time_s + 0.2 * max(0.0, wall_dt - self._frame_step_s)
        self._frame_step_s = 0.0
        if c.paused:
            return
        spf = self.scene.steps_per_frame
        share = min(max(c.step_share, 0.0), 0.9)
        budget = max(c.step_budget_s, share / (1.0 - share) * self.draw_time_s)
        by_budget = budget / max(self.step_time_s, 1e-7)
        by_speed = self.controls.speed * max(wall_dt, 1e-3) / self.sim.dt
        n = int(max(1, min(spf - self.steps_in_frame, by_budget, by_speed)))
        self._step(n)

    def single_frame(self):
        self._step(self.scene.steps_per_frame - self.steps_in_frame)

    def _step(self, n: int):
        t0 = time.perf_counter()
        self.sim.step(n)
        spent = time.perf_counter() - t0
        self.step_time_s = 0.8 * self.step_time_s + 0.2 * spent / n
        self._frame_step_s += spent
        self.steps_in_frame += n
        if self.steps_in_frame >= self.scene.steps_per_frame:
            self.steps_in_frame = 0
            self.sim.frames_done += 1
            try:
                self.sim.check_health()
            except SimulationDiverged as exc:  # stop here, keep the window and the recording
                self.controls.paused = True
                self.say(str(exc), error=True, seconds=60.0)
            self._record_frame()

    def reset(self):
        self.sim.reset()
        self.steps_in_frame = 0
        self.say("reset to the initial wall (map kept)")

    def toggle_pause(self):
        self.controls.paused = not self.controls.paused

    def toggle_gravity(self):
        c = self.controls
        c.gravity_on = not c.gravity_on
        self.sim.set_gravity(self.scene.sim.gravity_m_s2 if c.gravity_on else (0.0, 0.0, 0.0))

    def toggle_debris(self):
        c = self.controls
        c.debris_on = not c.debris_on
        self.sim.enable_debris(c.debris_on)

    def play_shots(self):
        self.sim.play_shots()

    def clear_balls(self):
        self.sim.clear_balls()

    def quit(self):
        self._running = False

    @property
    def fracture_settings(self):
        """The FractureSpec in effect (what the sliders show); the scene keeps the one it started with."""
        return self.sim.fracture_settings

    def set_fracture(self, **values):
        """Regroup with new fracture settings (p0, pH, n, ...) when any moved by more than f32 round-off."""
        fr = self.fracture_settings
        if any(abs(v - getattr(fr, k)) > 1e-5 * abs(getattr(fr, k)) for k, v in values.items()):
            self.regroup("sliders", **values)

    # --- the mouse ------------------------------------------------------------------------------
    def press_wall(self, pixel):
        """A left click on the wall at `pixel` (window pixels, y down): fire, or start a stroke."""
        if self.controls.mode == "fire":
            self.fire_at(pixel)
        else:
            self._stroke = []
            self.paint_at(pixel)

    @property
    def painting(self) -> bool:
        """A stroke is under way (paint mode, the button not yet released)."""
        return self._stroke is not None and self.controls.mode == "paint"

    def begin_drag(self, kind: str, cursor):
        """Start turning ("orbit") or moving ("pan") the camera from `cursor` (window fractions, y up)."""
        self._drag = (kind, cursor)

    def drag_to(self, cursor):
        if self._drag is None:
            return
        kind, last = self._drag
        dx, dy = cursor[0] - last[0], cursor[1] - last[1]
        if not (dx or dy):
            return
        if kind == "pan":
            self.orbit.pan(-dx * self.size[0] / self.size[1], -dy)
        else:
            self.orbit.orbit(-dx * ORBIT_DEG_PER_WIDTH, -dy * ORBIT_DEG_PER_WIDTH * self.size[1] / self.size[0])
        self._drag = (kind, cursor)

    def end_drag(self):
        self._drag = None

    # --- the camera and the look ----------------------------------------------------------------
    def zoom(self, factor: float):
        self.orbit.zoom(factor)

    def turn_view(self, yaw_deg: float, pitch_deg: float):
        self.orbit.orbit(yaw_deg, pitch_deg)

    def reset_view(self):
        self.orbit.reset()

    def set_mode(self, mode: str):
        self.controls.mode = mode
        if mode == "paint":
            self.controls.color_mode = "map"  # see the map while painting it

    def next_colour_mode(self):
        modes = list(COLOR_MODES)
        self.controls.color_mode = modes[(modes.index(self.controls.color_mode) + 1) % len(modes)]

    def toggle_help(self):
        self.controls.show_help = not self.controls.show_help

    # --- firing -----------------------------------------------------------------------------------
    def fire_at(self, pixel) -> int:
        """Shoot a ball along the camera ray through `pixel` (window pixels, y down)."""
        from app.sandbox.painting import camera_ray, wall_hit
        md, c = self.sim.model, self.controls
        cam = self.orbit.camera()
        origin, direction = camera_ray(cam, pixel, self.size)
        hit = wall_hit(cam, pixel, self.size, md.box_lo, md.box_hi)
        target = hit.point if hit is not None else origin + direction * np.linalg.norm(
            np.asarray(cam.lookat) - origin)
        start = target - direction * (c.ball_start_m + c.ball_radius_m)
        try:
            slot = self.sim.fire(start, direction * c.ball_speed_m_s, c.ball_radius_m, c.ball_density_kg_m3, recycle=True)
        except SceneError as exc:  # too fast for this scene's step: say so, keep running
            self.say(str(exc), error=True)
            return -1
        self.balls_fired += 1
        return slot

    # --- the map ----------------------------------------------------------------------------------
    def paint_at(self, pixel) -> bool:
        from app.sandbox.painting import wall_hit
        md, c = self.sim.model, self.controls
        hit = wall_hit(self.orbit.camera(), pixel, self.size, md.box_lo, md.box_hi)
        if hit is None:
            return False
        if self._stroke and self._stroke[-1] == (hit.u, hit.v):
            return True  # the mouse has not moved: do not thicken the dab
        self._stroke = (self._stroke or []) + [(hit.u, hit.v)]
        pts = self._stroke[-2:]
        self.canvas.stroke(pts, c.brush_radius, hard=c.brush_hard, softness=c.brush_softness)
        self.sim.map = self.canvas.to_map("painted")  # the map colour mode shows the stroke live
        return True

    def end_stroke(self):
        if self._stroke:
            self.regroup("stroke")
            self.autosave()
        self._stroke = None

    def regroup(self, why: str = "", **changes):
        """Regroup the bonds from the current canvas (and fracture changes) in place."""
        self.sim.map = self.canvas.to_map("painted")
        if self.fracture_settings.strategy == "uniform":
            changes.setdefault("strategy", "hierarchical")  # a map means the paper's grouping
        try:
            self.sim.regroup(self.sim.map, **changes)
        except (SceneError, ValueError) as exc:
            self.say(str(exc), error=True)
            return
        self.regroups += 1
        g = self.sim.grouping
        self.say(f"regrouped ({why}): H = {g.top_level}, {int(g.hard_elements.sum()) if g.hard_elements is not None else 0}"
                 f" hard elements, {1e3 * self.sim.last_regroup_s:.1f} ms", seconds=3.0)

    def toggle_brush(self):
        self.controls.brush_hard = not self.controls.brush_hard

    def resize_brush(self, factor: float):
        self.controls.brush_radius = min(0.5, max(0.01, self.controls.brush_radius * factor))

    def edit_map(self, action: str):
        getattr(self.canvas, action)()
        self.regroup(action)
        self.autosave()

    def load_map(self, path):
        from sim.scene.brittleness import MapError, load_map
        from app.sandbox.painting import MapCanvas
        md = self.sim.model
        wall_w, wall_h = (md.box_hi - md.box_lo)[:2]
        try:
            self.canvas = MapCanvas.from_map(load_map(path), aspect=wall_w / wall_h)
        except (MapError, OSError, ValueError) as exc:
            self.say(f"cannot load {path}: {exc}", error=True)
            return False
        self.regroup(f"loaded {Path(path).name}")
        self.controls.color_mode = "map"
        return True

    def sample_maps(self) -> list[Path]:
        return sorted(self.maps_dir.glob("*.png")) if self.maps_dir.is_dir() else []

    def load_sample_map(self, index: int):
        """Load the index-th map of the maps folder (keys 1-9 are indices 0-8)."""
        maps = self.sample_maps()
        if index < len(maps):
            self.load_map(maps[index])
        else:
            self.say(f"there is no map {index + 1} in {self.maps_dir}/ ({len(maps)} maps)", error=True)

    def load_next_sample_map(self):
        """Load the map after the last one loaded from the maps folder (the first, to begin with)."""
        maps = self.sample_maps()
        if not maps:
            self.say(f"there are no maps in {self.maps_dir}/", error=True)
            return
        self._next_map += 1
        self.load_sample_map(self._next_map % len(maps))

    def save_map(self):
        path = self.out_dir / f"map_{time.strftime('%Y%m%d-%H%M%S')}.png"
        try:
            self.out_dir.mkdir(parents=True, exist_ok=True)
            self.canvas.save_png(path)
            self.say(f"saved the map as {path}")
        except OSError as exc:
            self.say(f"cannot save the map: {exc}", error=True)

    def autosave(self):
        if self.autosave_path is None:
            return
        try:
            self.autosave_path.parent.mkdir(parents=True, exist_ok=True)
            self.canvas.autosave(self.autosave_path)
        except OSError as exc:
            self.say(f"cannot autosave the map to {self.autosave_path}: {exc}", error=True)

    # --- recording and screenshots ---------------------------------------------------------------
    def toggle_recording(self):
        if self.recorder is not None:
            self.stop_recording()
            return
        from sim.measure.io import free_path
        from app.render.video import FrameWriter
        from app.render.viewers import OffscreenViewer
        # two recordings in one second get -2, -3 ...: an earlier one (or its exports) is never replaced
        path = free_path(self.out_dir / f"{self.scene.name}_{time.strftime('%Y%m%d-%H%M%S')}.mp4",
                         companions=lambda p: [p.with_suffix(f".{e}") for e in self.exports])
        try:
            self.out_dir.mkdir(parents=True, exist_ok=True)
            if not os.access(self.out_dir, os.W_OK):
                raise OSError(f"{self.out_dir} is not writable")
            writer = FrameWriter("mp4", path, self.scene.sim.frame_rate_hz)
        except Exception as exc:  # noqa: BLE001  (imageio/ffmpeg raise several kinds)
            self.say(f"cannot record to {path}: {exc}", error=True)
            return
        if self._record_viewer is None:  # kept for the next recording: GGUI 1.7 crashes destroying a second window
            self._record_viewer = OffscreenViewer(size=self.record_size, color_mode=self.controls.color_mode)
        self.recorder = (writer, self._record_viewer)
        if self.exports:  # frame 0 is the wall as the recording starts
            from app.export.frames import FrameLog
            self._export_log = FrameLog(self.sim, color_mode=self.controls.color_mode)
            self._export_log.add(self.sim)
        self.say(f"recording {path} at {self.scene.sim.frame_rate_hz:g} frames per simulated second")

    def _record_frame(self):
        if self.recorder is None:
            return
        writer, viewer = self.recorder
        try:
            viewer.camera = self.orbit.camera()
            viewer.color_mode = self.controls.color_mode
            writer.append(viewer.render(self.sim))
            if self._export_log is not None:
                self._export_log.add(self.sim)
        except Exception as exc:  # noqa: BLE001  (keep what was recorded; keep the app running)
            self.say(f"recording stopped: {exc}", error=True)
            self.stop_recording()

    def stop_recording(self):
        if self.recorder is None:
            return
        writer, _ = self.recorder
        self.recorder = None
        writer.close()
        self.last_recording = {"path": str(writer.path), "frames": writer.count, "exports": []}
        self.say(f"wrote {writer.path} ({writer.count} frames)")
        log, self._export_log = self._export_log, None
        if log is not None:
            from app.export import write_exports
            paths = [writer.path.with_suffix(f".{e}") for e in self.exports]
            try:
                written = write_exports(log, self.sim, paths)
            except Exception as exc:  # noqa: BLE001  (the video is safe; keep the app running)
                self.say(f"cannot export the recording: {exc}", error=True)
                return
            self.last_recording["exports"] = list(written)
            self.say(f"wrote {writer.path} ({writer.count} frames) and " + ", ".join(
                f"{Path(p).name} ({s:.1f} s)" for p, s in written.items()))

    @property
    def recorded_frames(self) -> int | None:
        """Frames of the recording under way, None when not recording."""
        return None if self.recorder is None else self.recorder[0].count

    def request_screenshot(self):
        """Save the next shown frame, panel included (taken in the loop, once it is drawn)."""
        self._screenshot_due = True

    def screenshot(self, window):
        path = self.out_dir / f"screenshot_{time.strftime('%Y%m%d-%H%M%S')}_{self.frame_count}.png"
        try:
            self.out_dir.mkdir(parents=True, exist_ok=True)
            window.save_image(str(path))
            self.last_screenshot = str(path)
            self.say(f"screenshot {path}")
        except Exception as exc:  # noqa: BLE001
            self.say(f"cannot write the screenshot {path}: {exc}", error=True)

    # --- status -----------------------------------------------------------------------------------
    def refresh_stats(self, now: float, fps: float):
        st = self.stats
        st.fps = 0.9 * st.fps + 0.1 * fps if st.fps else fps
        if now - st.updated < 0.5:
            return
        snap = self.sim.snapshot()
        st.bonds_broken = int((~snap["bond_intact"]).sum())
        st.fragments = int(len(np.unique(snap["fragment_id"])))
        iou = self.sim.shape_iou(snap)
        st.shape_iou = float(iou) if iou is not None and np.isfinite(iou) else None
        st.history.append((now, self.sim.time_s))
        st.history = [h for h in st.history if now - h[0] < 3.0]
        if len(st.history) > 1 and st.history[-1][0] > st.history[0][0]:
            st.real_time_factor = (st.history[-1][1] - st.history[0][1]) / (st.history[-1][0] - st.history[0][0])
        st.updated = now

    def status(self) -> dict:
        st, sim = self.stats, self.sim
        pos = sim.state.elem_pos.to_numpy()
        levels = np.asarray(sim.grouping.levels)
        return {
            "scene": self.scene.name, "frame": self.frame_count, "sim_frames": sim.frames_done,
            "sim_time_s": sim.time_s, "window_fps": st.fps, "real_time_factor": st.real_time_factor,
            "elements": sim.model.n_elements, "bonds": sim.model.n_bonds, "bonds_broken": st.bonds_broken,
            "fragments": st.fragments, "levels": sim.grouping.top_level, "shape_iou": st.shape_iou,
            "balls_fired": self.balls_fired, "regroups": self.regroups, "map_version": self.canvas.version,
            "hard_fraction": float(np.mean(self.canvas.hardness >= 0.5)),
            "positions_sha1": hashlib.sha1(np.ascontiguousarray(pos).tobytes()).hexdigest(),
            "bond_levels_sha1": hashlib.sha1(np.ascontiguousarray(levels).tobytes()).hexdigest(),
            "wall_box_m": [list(map(float, sim.model.box_lo)), list(map(float, sim.model.box_hi))]
            if sim.model.box_lo is not None else None,
            "window_size": list(self.size),
            "camera": {"target": list(map(float, self.orbit.target)), "yaw_deg": self.orbit.yaw_deg,
                       "pitch_deg": self.orbit.pitch_deg, "distance_m": self.orbit.distance_m,
                       "fov_deg": self.orbit.fov_deg},
            "paused": self.controls.paused, "mode": self.controls.mode, "color_mode": self.controls.color_mode,
            "debris": self.controls.debris_on, "gravity": self.controls.gravity_on,
            "recording": self.recorder is not None, "last_recording": self.last_recording,
            "last_screenshot": self.last_screenshot,
            "messages": [m.text for m in self.messages if m.until > time.time()],
        }

    def write_status(self, now: float, force: bool = False):
        if self.status_file is None or (not force and now - self._status_written < 0.25):
            return
        tmp = self.status_file.with_suffix(self.status_file.suffix + ".tmp")
        tmp.write_text(json.dumps(self.status(), indent=1))
        os.replace(tmp, self.status_file)
        self._status_written = now

    # --- the loop ---------------------------------------------------------------------------------
    def run(self) -> int:
        window = self.viewer.open()
        self.say("H: help  |  LMB: fire (F) / paint (P)  |  RMB: orbit  |  Space: pause", seconds=10)
        last = time.perf_counter()
        try:
            while window.running and self._running:
                now = time.perf_counter()
                wall_dt, last = now - last, now
                panel.handle_input(self, window)
                self.advance(wall_dt)
                # host reads of Taichi fields go before drawing: done between show() and the next
                # draw, they left the cell mesh out of the shown frame (GGUI 1.7, visible window)
                self.refresh_stats(time.time(), 1.0 / max(wall_dt, 1e-6))
                self.write_status(time.time())
                self.viewer.camera = self.orbit.camera()
                self.viewer.color_mode = self.controls.color_mode
                self.viewer.begin()
                self.viewer.draw(self.sim)
                panel.draw(self, window.get_gui())
                if self._screenshot_due:
                    self._screenshot_due = False
                    self.screenshot(window)
                self.viewer.show()
                self.frame_count += 1
        except KeyboardInterrupt:
            pass
        finally:
            self.stop_recording()
            self.autosave()
            self.write_status(time.time(), force=True)
            self.viewer.close()
        return 0
