"""What an export holds: the simulated frames of a run, gathered from a Simulation frame by frame
(`FrameLog`), and at the end everything a writer needs in plain numpy (`ExportData`).

The writers (`app/export/gltf.py`, `app/export/usd.py`) read only `ExportData`, never the
Simulation, so they can be tested on made-up data and a file can be written after the run.

Frame k is at exactly k / fps seconds (the scene's dt is 1 / (fps x steps per frame), so the
simulated clock agrees up to its f32 round-off): frame 0 is the wall before the first step.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from app.render.colours import COLOR_MODES, element_colours, per_element_mean
from app.render.shapes import chip_size

COLOUR_STEPS = 32  # a mode's colours are rounded to 1/32 steps, so a few dozen materials serve a whole wall


@dataclass(eq=False)
class Debris:
    """Fine debris pieces, each its own identity for the whole export (a slot of the simulation's
    ring reused for a new piece is a new piece here). Poses are (frames, pieces, ...); a piece is
    shown (`visible`) only while it flies or lies; `scale` is its size as a fraction of the chip."""
    chip_vertices: np.ndarray    # (6, 3) m, body frame: app.render.shapes.CHIP_VERTICES x chip_size
    chip_triangles: np.ndarray   # (8, 3)
    owner: np.ndarray            # (P,) element that shed the piece
    pos: np.ndarray              # (F, P, 3) float32, m
    quat: np.ndarray             # (F, P, 4) float32, (w, x, y, z)
    scale: np.ndarray            # (F, P) float32; 0 where not visible
    visible: np.ndarray          # (F, P) bool


@dataclass(eq=False)
class ExportData:
    scene_name: str
    fps: float
    times_s: np.ndarray                  # (F,) float64, frame k at k / fps
    element_radius_m: float
    cells: object                        # sim.build.voronoi.VoronoiCells (body frames), None: spheres
    elem_pos: np.ndarray                 # (F, N, 3) float32, m
    elem_quat: np.ndarray                # (F, N, 4) float32, (w, x, y, z), sign-continuous in time
    ball_radius: np.ndarray              # (B,) m
    ball_pos: np.ndarray                 # (F, B, 3) float32
    ball_quat: np.ndarray                # (F, B, 4) float32
    ball_visible: np.ndarray             # (F, B) bool: launched (or due) by then
    fragment_id: np.ndarray              # (N,) int, at the last frame (0: the largest piece)
    bond_level: np.ndarray               # (N,) mean hierarchy level of the element's bonds (NaN: none)
    break_time_s: np.ndarray             # (N,) first time one of its bonds broke (NaN: none did)
    hard: Optional[np.ndarray]           # (N,) bool in the painted hard region, None without a map
    colours: dict                        # colour mode -> (N, 3) float32 in [0, 1], rounded to COLOUR_STEPS
    color_mode: str                      # the colour mode shown by default
    debris: Optional[Debris] = None
    info: dict = field(default_factory=dict)   # scene-level facts for the file's metadata

    @property
    def n_frames(self) -> int:
        return len(self.times_s)

    @property
    def n_elements(self) -> int:
        return self.elem_pos.shape[1]

    def element_extras(self, i: int) -> dict:
        """Per-element facts the files carry (glTF `extras`, USD primvars): a fact that does not
        apply (no bond ever broke, no bonds, no map) is left out."""
        facts = {"element": int(i), "fragment_id": int(self.fragment_id[i])}
        if np.isfinite(self.bond_level[i]):
            facts["bond_level"] = float(self.bond_level[i])
        if np.isfinite(self.break_time_s[i]):
            facts["break_time_s"] = float(self.break_time_s[i])
        if self.hard is not None:
            facts["hard"] = bool(self.hard[i])
        return facts


class FrameLog:
    """Poses of the elements, balls and (optionally) debris of a Simulation, one `add(sim)` per
    frame; `finish(sim)` gives the ExportData. Memory: 28 bytes per element and frame (a
    10^5-element wall: 2.8 MB a frame), plus 33 bytes per debris slot and frame."""

    def __init__(self, sim, color_mode: str = "material", debris: Optional[bool] = None):
        if color_mode not in COLOR_MODES:
            raise ValueError(f"colour mode {color_mode!r} is not one of {', '.join(COLOR_MODES)}")
        self.color_mode = color_mode
        self.with_debris = sim.debris is not None if debris is None else bool(debris) and sim.debris is not None
        self._frames: list[dict] = []

    def __len__(self):
        return len(self._frames)

    def add(self, sim):
        st = sim.state.to_numpy()
        frame = {key: st[key].astype(np.float32) for key in ("elem_pos", "elem_quat", "ball_pos", "ball_quat")}
        # a ball shows from its launch time on (the step makes it active at its first step after)
        frame["ball_active"] = st["ball_active"] | (sim.control.ball_launch_time.to_numpy() <= st["time_s"])
        if self.with_debris and sim.debris is None:  # debris turned off (the app): none shown this frame
            frame["debris"] = None
        elif self.with_debris:
            d = sim.debris
            frame["debris"] = {"pos": d.pos.to_numpy().astype(np.float32), "quat": d.quat.to_numpy().astype(np.float32),
                               "scale": d.scale.to_numpy().astype(np.float32), "owner": d.owner.to_numpy(),
                               "alive": d.alive.to_numpy().astype(bool), "count": int(d.count[None])}
        self._frames.append(frame)

    def finish(self, sim, snap=None) -> ExportData:
        """The ExportData of the frames added; snap: `sim.snapshot()` of now, if the caller has it."""
        if not self._frames:
            self.add(sim)  # nothing simulated: the wall as it stands
        md, frames = sim.model, self._frames
        fps = float(sim.scene.sim.frame_rate_hz)
        stack = {key: np.stack([f[key] for f in frames]) for key in ("elem_pos", "elem_quat", "ball_pos", "ball_quat",
                                                                     "ball_active")}
        snap = sim.snapshot() if snap is None else snap
        level_mean, _ = per_element_mean(md.n_elements, md.bond_pairs, np.asarray(sim.grouping.levels)[:md.n_bonds])
        colours = {mode: _rounded(element_colours(sim, mode)) for mode in COLOR_MODES}
        return ExportData(
            scene_name=sim.scene.name, fps=fps, times_s=np.arange(len(frames), dtype=np.float64) / fps,
            element_radius_m=float(md.elem_radius), cells=md.cells,
            elem_pos=stack["elem_pos"], elem_quat=continuous(stack["elem_quat"]),
            ball_radius=snap["ball_radius"].astype(np.float64), ball_pos=stack["ball_pos"],
            ball_quat=continuous(stack["ball_quat"]), ball_visible=stack["ball_active"].astype(bool),
            fragment_id=snap["fragment_id"].astype(np.int64), bond_level=level_mean,
            break_time_s=_first_break(md.n_elements, md.bond_pairs, snap["bond_intact"], snap["bond_broken_time"]),
            hard=None if sim.grouping.hard_elements is None else np.asarray(sim.grouping.hard_elements, bool),
            colours=colours, color_mode=self.color_mode,
            debris=self._debris(md) if self.with_debris else None,
            info={"scene": sim.scene.name, "elements": md.n_elements, "bonds": md.n_bonds, "dt_s": sim.dt,
                  "frame_rate_hz": fps, "frames": len(frames), "seed": sim.scene.sim.seed,
                  "bonds_broken": int((~snap["bond_intact"]).sum()), "map": sim.fracture_settings.map or None,
                  "color_modes": list(COLOR_MODES)})

    def _debris(self, md) -> Optional[Debris]:
        none = {"alive": np.zeros(0, bool), "count": 0}
        logs = [f["debris"] or none for f in self._frames]
        seen = {}  # (epoch, piece index: the k-th shed) -> (column, owner)
        rows, epoch, last_count = [], 0, 0
        for log in logs:
            cap = len(log["alive"])
            if log["count"] < last_count:  # the debris were reset (the app's reset): pieces count anew
                epoch += 1
            last_count = log["count"]
            slots = np.flatnonzero(log["alive"])
            # the k-th piece shed went into slot k % cap: the newest piece a live slot can hold
            piece = slots + ((log["count"] - 1 - slots) // max(cap, 1)) * cap
            for s, p in zip(slots, piece):
                seen.setdefault((epoch, int(p)), (len(seen), int(log["owner"][s])))
            rows.append((slots, [(epoch, int(p)) for p in piece]))
        n = len(seen)
        f = len(logs)
        pos, quat = np.zeros((f, n, 3), np.float32), np.tile(np.float32([1, 0, 0, 0]), (f, n, 1))
        scale, visible = np.zeros((f, n), np.float32), np.zeros((f, n), bool)
        for k, (log, (slots, piece)) in enumerate(zip(logs, rows)):
            cols = np.array([seen[p][0] for p in piece], dtype=np.int64)
            pos[k, cols], quat[k, cols] = log["pos"][slots], log["quat"][slots]
            scale[k, cols], visible[k, cols] = log["scale"][slots], True
        _hold_when_hidden(pos, quat, visible)
        owner = np.empty(n, np.int64)
        for col, o in seen.values():
            owner[col] = o
        from app.render.shapes import CHIP_TRIANGLES, CHIP_VERTICES
        size = chip_size(md.cells.vertices) if md.cells is not None else md.elem_radius
        return Debris(CHIP_VERTICES * size, CHIP_TRIANGLES.copy(), owner, pos, continuous(quat), scale, visible)


def continuous(quat: np.ndarray) -> np.ndarray:
    """(F, ..., 4) quaternions with each frame's sign chosen nearest the last frame's (q and -q are
    the same turn; interpolating between opposite signs would take the long way round)."""
    q = np.array(quat, dtype=np.float32, copy=True)
    for k in range(1, len(q)):
        flip = np.einsum("...i,...i->...", q[k], q[k - 1]) < 0.0
        q[k][flip] *= -1.0
    return q


def _hold_when_hidden(pos, quat, visible):
    """A hidden piece keeps the pose of its nearest visible frame (first before it appears, last
    after it goes), so interpolation into and out of sight does not slide it from the origin."""
    f = len(visible)
    for p in np.flatnonzero(visible.any(axis=0)):
        shown = np.flatnonzero(visible[:, p])
        first, last = shown[0], shown[-1]
        pos[:first, p], quat[:first, p] = pos[first, p], quat[first, p]
        if last + 1 < f:
            pos[last + 1:, p], quat[last + 1:, p] = pos[last, p], quat[last, p]


def _first_break(n: int, pairs, intact, broken_time) -> np.ndarray:
    t = np.where(~np.asarray(intact, bool), np.asarray(broken_time, np.float64), np.inf)
    out = np.full(n, np.inf)
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    np.minimum.at(out, pairs[:, 0], t)
    np.minimum.at(out, pairs[:, 1], t)
    out[~np.isfinite(out)] = np.nan
    return out


def _rounded(colours) -> np.ndarray:
    return (np.round(np.clip(np.asarray(colours, np.float64), 0.0, 1.0) * COLOUR_STEPS) / COLOUR_STEPS).astype(np.float32)
