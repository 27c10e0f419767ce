"""Simulation: the Model, its State, the Control and the Solver together, with frame stepping,
the user's actions (regroup, fire, gravity, reset), energies and summaries.

This is the Python API most users want:

    from sim import load_scene, Simulation
    sim = Simulation.from_scene(load_scene("scenes/default.toml"), arch="cpu")
    for _ in range(60):
        sim.step_frame()
    print(sim.summary())
"""
from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path

import numpy as np

from sim.build.bonds import CRITERIA
from sim.build.model import Model, ball_mass_inertia, build_model, shot_arrays
from sim.build.pages import small_pages
from sim.fracture.strengths import FractureControl, Grouping
from sim.measure.fragments import fragment_ids, fragment_table
from sim.measure.metrics import fragment_statistics, shape_iou, shape_statistics, standing_fragment_iou
from sim.scene.brittleness import load_scene_map
from sim.scene.spec import FractureSpec, Scene, SceneError, check_value

KEEP = object()  # regroup(): keep the current map


FREE_FALL_M = 10.0  # m: the speed limit of check_health allows a fall from this high
FIRE_BACKOFF_M = 2.0  # m: how far back along its flight `fire` may move a ball's start off the pieces in its way


class SimulationDiverged(RuntimeError):
    """Positions or velocities became NaN/Inf; `step` is the step count when it was found and
    `where` maps "element" / "element velocity" / "ball" to the offending indices."""

    def __init__(self, message: str, step: int, where: dict):
        super().__init__(message)
        self.step, self.where = step, where


class Simulation:
    @small_pages()  # the start's host arrays (regrouping, energies: ~2 s of page compaction at 10^5)
    def __init__(self, model: Model, arch: str | None = None, precision: str | None = None):
        from sim.runtime import init_taichi
        from sim.step.settle import settle
        from sim.step.solver import Structure
        from sim.step.workspace import acquire, bond_capacity
        scene = model.scene
        setup_start = time.perf_counter()
        self.arch_requested = arch or scene.sim.arch
        self.precision = precision or scene.sim.precision
        bound = model.stable_dt_estimate()
        if scene.dt > bound and not scene.sim.allow_unstable_dt:
            raise SceneError(f"a time step of {scene.dt:.4g} s ({scene.steps_per_frame} steps per frame) exceeds the "
                             f"stability bound 2 / omega_max = {bound:.4g} s of this scene's stiffest bond and contact; "
                             f"set sim.dt_s <= {bound:.4g} (or sim.allow_unstable_dt = true to try anyway)",
                             scene.source, "sim.dt_s")
        from sim.build.travel import check_step_travel
        if not scene.sim.allow_unstable_dt:
            check_step_travel(scene, model.elem_radius, model.elem_vel0, scene.source)  # no tunnelling
        self.arch = init_taichi(self.arch_requested, self.precision)
        self.model = model
        extent = float(np.abs(model.elem_pos0).max()) + model.elem_radius  # sets the positions' precision
        structure = Structure.of(scene, model.n_elements, bond_capacity(model.n_bonds), extent)
        self._workspace, self._release = acquire(structure, self)
        ws = self._workspace
        self.model_fields, self.state, self.control, self.solver = ws.model, ws.state, ws.control, ws.solver
        self.model_fields.upload(model)
        self.debris_enabled = False
        self._rewind()
        self.wall_time_s = 0.0
        self.frames_done = 0
        self.fracture = FractureControl(model)
        self.fracture_settings: FractureSpec = scene.fracture  # in effect now; regroup replaces it
        self.map = load_scene_map(scene.fracture, Path(scene.source_dir) if scene.source_dir else None)
        self.grouping = None
        self.regroup()
        t0 = time.perf_counter()
        phases = dict(model.info.get("build_phases_s", {}), setup=t0 - setup_start)
        self._settled_pose, self.settle_steps = settle(model, self.state, self.control, self.solver, phases)
        model.drop_stiffness()  # the stability bound's K, where no equilibrium took it
        self._sync()
        self.settle_time_s = time.perf_counter() - t0 if self._settled_pose is not None else 0.0
        self.build_phases_s = phases  # seconds per part of getting ready to step (summary's build_phases_s)
        from sim.step.equilibrium import buckling_warning
        # what a user should know of this scene before it runs (summary's warnings; the CLI prints them)
        self.warnings = [w for w in (buckling_warning(model),) if w]
        self._debris = None
        self.enable_debris(scene.debris.enabled)
        self.fastest_launch_m_s = max([float(np.linalg.norm(shot.velocity_m_s)) for shot in scene.shots] + [0.0])
        # the kinetic energy every ball brings (J): what a pinched element can be given at most
        self.launched_energy_j = sum(0.5 * float(ball_mass_inertia(shot.radius_m, shot.density_kg_m3)[0])
                                     * float(np.dot(shot.velocity_m_s, shot.velocity_m_s)) for shot in scene.shots)
        self._initial_speed_scale_m_s = None  # taken when first asked for (initial_speed_scale_m_s)

    def close(self):
        """Give the Taichi fields and compiled kernels back for the next simulation of the same
        structure (done anyway when this object is collected); this object is unusable after."""
        self._release()
        self.state = self.control = self.solver = self.model_fields = self._workspace = None
        self._debris, self.debris_enabled = None, False  # the pooled Debris is the next owner's

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    @classmethod
    def from_scene(cls, scene: Scene, arch: str | None = None, precision: str | None = None,
                   with_cells: bool = False, progress=None) -> "Simulation":
        from sim.runtime import init_taichi
        init_taichi(arch or scene.sim.arch, precision or scene.sim.precision)  # first: the build runs on it
        return cls(build_model(scene, with_cells=with_cells, progress=progress), arch, precision)

    # --- stepping -------------------------------------------------------------
    @property
    def scene(self) -> Scene:
        return self.model.scene

    @property
    def dt(self) -> float:
        return self.scene.dt

    @property
    def time_s(self) -> float:
        return float(self.state.time[None])

    def step(self, count: int = 1):
        t0 = time.perf_counter()
        self.solver.step(count)
        if self.debris is not None:  # one launch per call: sheds and moves the debris up to now
            self.debris.advance(self.state.steps * self.dt)  # the host's clock: reading the State's would sync
        self._sync()  # the call's one host synchronisation (so wall_time_s is the stepping's)
        self.wall_time_s += time.perf_counter() - t0

    def enable_debris(self, enabled: bool = True):
        """Turn fine debris on (allocated the first time) or off (then no debris kernel runs; the
        pieces already shed stay put and carry on when debris come back on; bonds broken while
        debris were off shed nothing)."""
        self.debris_enabled = bool(enabled)
        self.control.debris_feed_on = self.debris_enabled  # the step records collision energies only for debris
        if enabled and self._debris is None:
            spec = self.scene.debris
            self._debris = self._workspace.debris(spec.max_pieces)
            self._debris.configure(self.model, spec, self.scene.sim.seed)
        if enabled:
            self._debris.last_time = self.time_s

    @property
    def debris(self):
        """The `sim.step.debris.Debris` while debris are on, else None."""
        return self._debris if self.debris_enabled else None

    @property
    def initial_speed_scale_m_s(self) -> float:
        """What the start itself can give an element (m/s): its initial speed, or all the elastic
        energy stored at t = 0 (initial overlaps, the settled wall's load) put into the lightest
        element. Taken on the first call, from the start's pose: the host energies cost 13 s at 10^6
        elements, and a healthy run never needs them (see check_health)."""
        if self._initial_speed_scale_m_s is None:
            from sim.measure.energy import energies
            e = energies(self.model, self._start_arrays())
            elastic = max(0.0, e["bond_j"] + e["contact_j"])
            self._initial_speed_scale_m_s = max(
                float(np.linalg.norm(self.model.elem_vel0, axis=1).max(initial=0.0)),
                math.sqrt(2.0 * elastic / float(self.model.elem_mass.min())))
        return self._initial_speed_scale_m_s

    def _start_arrays(self) -> dict:
        """The state at t = 0, as much of it as `energies` reads: the settled pose (or the packing),
        every bond and anchor intact (State.reset), no ball launched yet."""
        md = self.model
        identity = np.tile([1.0, 0.0, 0.0, 0.0], (md.n_elements, 1))  # State.reset's orientations
        pose = self._settled_pose or {"elem_pos": md.elem_pos0.astype(self.state.np_position), "elem_quat": identity}
        anchored = np.zeros(md.n_elements, dtype=bool)
        anchored[md.anchor_elem] = True
        return {"elem_pos": pose["elem_pos"], "elem_quat": pose["elem_quat"], "elem_vel": md.elem_vel0,
                "elem_omega": md.elem_omega0, "bond_intact": np.ones(md.n_bonds, dtype=bool),
                "elem_anchored": anchored, "ball_active": np.zeros(0, dtype=bool), "ball_pos": np.zeros((0, 3)),
                "ball_radius": np.zeros(0)}

    def speed_limit_m_s(self, with_start: bool = True) -> float:
        """No element of a healthy run moves faster than this: the faster of 3 x the fastest ball
        launched (a light body struck by a heavy one leaves at up to 2 x its speed) and the lightest
        element carrying the kinetic energy of every ball launched, or the start's own speed scale;
        plus a free fall from FREE_FALL_M, plus 1 m/s. The energy is the bound that holds: an element
        pinched between a ball and the floor is shot out at 78 m/s by a 15 m/s steel ball, at any
        step (tests/test_stability.py), and the app read that as a blow-up. An unstable step pumps
        energy in without end, so it still passes this within a few frames. with_start=False
        leaves the start's speed scale out: a lower limit that costs nothing, past which
        check_health asks for the full one."""
        g = float(np.linalg.norm(self.scene.sim.gravity_m_s2))
        pinched = math.sqrt(2.0 * self.launched_energy_j / float(self.model.elem_mass.min()))
        fastest = max(3.0 * self.fastest_launch_m_s, pinched,
                      3.0 * (self.initial_speed_scale_m_s if with_start else 0.0))
        return fastest + math.sqrt(2.0 * g * FREE_FALL_M) + 1.0

    def check_health(self):
        """Raise SimulationDiverged naming the elements and the step if any position or velocity is no
        longer finite, or an element moves faster than `speed_limit_m_s` (an unstable time step
        pumps energy in until every bond has snapped, with finite but absurd speeds). Reads the
        state once: call it per frame, not per step."""
        st = self.state
        bad = {}
        vel = st.elem_vel.to_numpy()
        for name, values in (("element", st.elem_pos.to_numpy()), ("element velocity", vel),
                             ("ball", st.ball_pos.to_numpy())):
            rows = np.flatnonzero(~np.isfinite(values).all(axis=1))
            if len(rows):
                bad[name] = rows
        overflow = self.solver.grid.overflow.to_numpy()
        if overflow.any():
            from sim.step.neighbours import BUCKET_CAPACITY, ELEMENT_BALLS, OVERFLOW_KINDS
            g = self.solver.grid
            capacity = {"neighbour list": f"{g.list_capacity} elements within 2 r + skin of an element",
                        "grid bucket": f"{BUCKET_CAPACITY} elements per grid bucket",
                        "balls of an element": f"{ELEMENT_BALLS} balls within reach of an element",
                        "ball list": f"{g.ball_capacity} elements within reach of a ball"}
            cause = {"neighbour list": "elements overlap deeply: reduce sim.neighbour_skin_radii or the initial overlaps",
                     "grid bucket": "elements are packed far denser than a packing",
                     "balls of an element": "balls pile up: fewer or smaller balls",
                     "ball list": "a ball is buried in elements: a smaller ball"}
            over = {kind: int(n) for kind, n in zip(OVERFLOW_KINDS, overflow) if n > 0}
            said = "; ".join(f"the {kind} by {n} (capacity {capacity[kind]}: {cause[kind]})" for kind, n in over.items())
            raise SimulationDiverged(
                f"by step {st.steps} (t = {self.time_s:.6g} s) contacts were missed: overflowed {said}",
                st.steps, {"neighbour overflow": max(over.values()), **{f"{kind} overflow": n for kind, n in over.items()}})
        speed = np.linalg.norm(vel, axis=1)
        limit = self.speed_limit_m_s(with_start=False)  # the start's part only where it matters: the same answer
        if speed.max(initial=0.0) > limit:
            limit = self.speed_limit_m_s()
        fast = np.flatnonzero(speed > limit)
        if len(fast) and not bad:
            raise SimulationDiverged(
                f"the simulation blew up by step {self.state.steps} (t = {self.time_s:.6g} s, after frame "
                f"{self.frames_done}): element {fast[np.argmax(speed[fast])]} moves at {speed.max():.4g} m/s and "
                f"{len(fast)} elements move faster than {limit:.4g} m/s (3 x the fastest ball launched or initial "
                f"speed, or all the balls' kinetic energy in the lightest element, plus a fall from {FREE_FALL_M:g} m: "
                f"more than any collision can give); dt = {self.dt:.4g} s against the "
                f"stability bound {self.model.stable_dt_estimate():.4g} s", self.state.steps, {"element speed": fast})
        if bad:
            steps = self.state.steps
            where = "; ".join(f"{name} {', '.join(map(str, rows[:5]))}{' ...' if len(rows) > 5 else ''} "
                              f"({len(rows)} in all)" for name, rows in bad.items())
            raise SimulationDiverged(
                f"the simulation diverged (non-finite values) by step {steps} (t = {self.time_s:.6g} s, after frame "
                f"{self.frames_done}): {where}; dt = {self.dt:.4g} s against the stability bound "
                f"{self.model.stable_dt_estimate():.4g} s", steps, bad)

    def step_frame(self):
        self.step(self.scene.steps_per_frame)
        self.frames_done += 1

    @property
    def initial_pos(self) -> np.ndarray:
        """Element centres at t = 0: the settled wall, or the packing when there was no settling."""
        if self._settled_pose is None:
            return self.model.elem_pos0
        return self._settled_pose["elem_pos"].astype(np.float64)

    def reset(self):
        """Back to the initial (settled) wall, no re-packing; the current bond strengths and levels
        are kept (they are the Control's, which a reset leaves alone but for gravity and shots)."""
        from sim.step.settle import start_at_rest
        self._rewind()
        if self._settled_pose is not None:
            self.state.load_pose(self._settled_pose)
            start_at_rest(self.scene, self.state, self.solver)
        self.frames_done = 0
        if self._debris is not None:
            self._debris.reset()

    def _rewind(self):
        """State at the packing, Control at the scene's (strengths kept), the solver starting over."""
        self.state.reset(self.model, self.model.n_bonds)
        self.control.reset(self.scene)
        self.control.debris_feed_on = self.debris_enabled
        self.solver.start()

    def regroup(self, bmap=KEEP, **changes) -> Grouping:
        """Regroup the bonds in place: new map (a BrittlenessMap, or None for no map) and/or new
        fracture settings (strategy, p0, pH, n, ...). Only bond_level and bond_strength change:
        no element moves, nothing is re-packed or re-allocated; works paused or running."""
        t0 = time.perf_counter()
        if changes:
            spec = dataclasses.replace(self.fracture_settings, **changes)
            for f in dataclasses.fields(spec):
                check_value(FractureSpec, f.name, getattr(spec, f.name), "regroup", f"fracture.{f.name}")
            self.fracture_settings = spec
        if bmap is not KEEP:
            self.map = bmap
        spec = self.fracture_settings
        if spec.strategy == "binary" and self.map is None:
            raise SceneError("the binary strategy needs a brittleness map", "regroup", "fracture.strategy")
        self.grouping = self.fracture.group(spec, self.map)
        anchors = self.grouping.anchor_strength
        self.control.set_strengths(self.grouping.strength, self.grouping.levels,
                                   np.ones(self.model.n_elements) if anchors is None else anchors)
        # nothing for the solver to redo: forces do not depend on p, breaking reads it every step
        self.last_regroup_s = time.perf_counter() - t0
        return self.grouping

    def fire(self, position, velocity, radius_m: float = 0.08, density_kg_m3: float = 7800.0,
             recycle: bool = False) -> int:
        """Launch a ball now from a free slot; returns the slot, or -1 when all slots are used
        (with recycle=True the oldest slot is reused instead). A start inside elements or balls is
        moved back along the flight until clear (`_clear_start`). SceneError for a ball too fast
        for the built time step (it would tunnel), or with no clear start."""
        from sim.build.travel import round_down, max_fire_speed
        speed, fastest = float(np.linalg.norm(velocity)), max_fire_speed(self.scene, self.model.elem_radius, radius_m)
        if speed > fastest:  # the step is fixed once built: a faster ball would tunnel (sim/build/travel.py)
            raise SceneError(f"a {radius_m:g} m ball at {speed:.4g} m/s would move too far per step of {self.dt:.4g} s "
                             f"(sim.max_step_travel_radii = {self.scene.sim.max_step_travel_radii:g}); fire at most "
                             f"{round_down(fastest)} m/s, or put the speed in the scene's shots so the step is chosen for it",
                             "fire", "velocity")
        slot = self.control.shots_used
        if slot >= self.state.n_balls:
            if not recycle:
                return -1
            slot = slot % self.state.n_balls
        start = self._clear_start(position, velocity, radius_m, slot)
        mass, inertia = ball_mass_inertia(radius_m, density_kg_m3)
        self._place_ball(slot, start, velocity, radius_m, mass, inertia, self.time_s)
        self.fastest_launch_m_s = max(self.fastest_launch_m_s, float(np.linalg.norm(velocity)))
        self.launched_energy_j += 0.5 * float(mass) * float(np.dot(velocity, velocity))
        self.control.shots_used += 1
        return slot

    def _clear_start(self, position, velocity, radius_m: float, slot: int) -> np.ndarray:
        """Where a ball fired from `position` starts: there, or moved back against its flight until
        it overlaps no element and no other ball in play. A ball placed inside pieces of the wall
        (flying debris in front of it, a click in the middle of a heap) pushes them out within a
        step at hundreds of m/s: the run blows up. SceneError when nothing is clear within
        FIRE_BACKOFF_M."""
        position, velocity = np.asarray(position, np.float64), np.asarray(velocity, np.float64)
        r = self.model.elem_radius
        in_play = self.state.ball_active.to_numpy().astype(bool) | np.isfinite(self.control.ball_launch_time.to_numpy())
        in_play[slot] = False  # the slot being (re)used
        centres = np.concatenate([self.state.elem_pos.to_numpy(), self.state.ball_pos.to_numpy()[in_play]]).astype(np.float64)
        reach = np.concatenate([np.full(self.model.n_elements, r), self.state.ball_radius.to_numpy()[in_play]]) + radius_m
        speed = float(np.linalg.norm(velocity))
        back = -velocity / speed * r if speed > 0.0 else np.zeros(3)  # one step of r back along the flight
        for k in range(int(FIRE_BACKOFF_M / r) + 1 if speed > 0.0 else 1):
            start = position + k * back
            if np.all(np.sum((centres - start) ** 2, axis=1) >= reach ** 2):
                return start
        raise SceneError(f"a {radius_m:g} m ball fired from {tuple(round(float(x), 4) for x in position)} would start "
                         f"inside elements or balls, and nothing is clear within {FIRE_BACKOFF_M:g} m behind it along "
                         f"its flight: fire from further away", "fire", "position")

    def _place_ball(self, slot, position, velocity, radius_m, mass_kg, inertia_kg_m2, launch_time_s, notify=True):
        """The one place a ball slot is set up: the step launches it at its time. The solver is told
        (its neighbour list is made at the next step) unless the caller tells it once for several."""
        self.state.place_ball(slot, position, velocity, radius_m, mass_kg, inertia_kg_m2)
        self.control.ball_launch_time[slot] = launch_time_s
        if notify:
            self.solver.notify_changed("balls")

    def clear_balls(self):
        """Remove every ball, flying or due (the scripted shots too, until `play_shots` or `reset`)."""
        self.state.ball_active.fill(0)
        self.control.ball_launch_time.fill(np.inf)
        self.control.shots_used = 0
        self.solver.notify_changed("balls")

    def play_shots(self):
        """Fire the scene's scripted shots again, their times counted from now (balls in their
        slots are replaced)."""
        shots, now = shot_arrays(self.scene), self.time_s
        for slot in range(len(self.scene.shots)):
            self._place_ball(slot, shots["pos"][slot], shots["vel"][slot], shots["radius"][slot], shots["mass"][slot],
                             shots["inertia"][slot], now + float(shots["launch_time"][slot]), notify=False)
        self.solver.notify_changed("balls")
        self.control.shots_used = max(self.control.shots_used, len(self.scene.shots))

    @property
    def gravity_m_s2(self) -> np.ndarray:
        """Gravity in effect now (the scene's until `set_gravity`)."""
        return self.control.gravity.to_numpy().astype(np.float64)

    def set_gravity(self, gravity_m_s2):
        """Change gravity while running (a 0-D field: no recompilation)."""
        self.control.gravity[None] = list(map(float, gravity_m_s2))
        self.solver.notify_changed("gravity")

    def notify_changed(self, what: str):
        """After writing `state` fields by hand (e.g. positions): see `Solver.notify_changed`."""
        self.solver.notify_changed(what)

    def _sync(self):
        import taichi as ti
        ti.sync()

    # --- looking at it ------------------------------------------------------
    def arrays(self) -> dict:
        """The state as numpy arrays, with the bond table and the strengths in effect: what energies
        and summaries read (`snapshot` adds the fragments)."""
        m = self.model.n_bonds
        out = self.state.to_numpy()
        strength, level = self.control.strengths(m)
        out.update(bond_pairs=self.model.bond_pairs.astype(np.int32), bond_strength=strength, bond_level=level)
        return out

    def snapshot(self) -> dict:
        snap = self.arrays()
        snap["fragment_id"] = fragment_ids(self.model.n_elements, self.model.bond_pairs, snap["bond_intact"])
        return snap

    def energies(self, snap: dict | None = None) -> dict:
        """Kinetic, gravitational, bond and contact energies in J, computed in float64 on the host."""
        from sim.measure.energy import energies
        return energies(self.model, snap or self.arrays())

    def shape_iou(self, snap: dict | None = None):
        """IoU of the hard region's elements with the elements still within 2r of where they were
        at t = 0 (None without a map)."""
        g = self.grouping
        if g is None or g.hard_elements is None:
            return None
        snap = snap or self.arrays()
        return shape_iou(g.hard_elements, snap["elem_pos"], self.initial_pos, 2.0 * self.model.elem_radius)

    def _shape_measures(self, snap: dict) -> dict:
        g = self.grouping
        if g is None or g.hard_elements is None:
            return {"standing_fragment_iou": None, "brittle_single_fraction": None, "hard_largest_piece_fraction": None}
        return {"standing_fragment_iou": standing_fragment_iou(g.hard_elements, snap["fragment_id"], snap["elem_pos"],
                                                               self.initial_pos, 2.0 * self.model.elem_radius),
                **shape_statistics(g.hard_elements, snap["fragment_id"])}

    def summary(self, snap: dict | None = None) -> dict:
        md, snap = self.model, snap or self.snapshot()
        counts, masses = fragment_table(snap["fragment_id"], md.elem_mass)
        broken = ~snap["bond_intact"]
        by = snap["bond_broken_by"]
        speeds = np.linalg.norm(snap["elem_vel"], axis=1)
        active = snap["ball_active"]
        if active.any():
            speeds = np.concatenate([speeds, np.linalg.norm(snap["ball_vel"][active], axis=1)])
        steps = self.state.steps
        e = self.energies(snap)
        return {
            "scene": self.scene.name,
            "elements": md.n_elements,
            "elements_requested": md.info.get("elements_requested", md.n_elements),
            "min_centre_distance_m": md.info["min_centre_distance_m"],
            "bonds": md.n_bonds,
            "bonds_broken": int(broken.sum()),
            "broken_by": {name: int((by == code).sum()) for code, name in enumerate(CRITERIA, start=1)},
            "anchors": int(len(md.anchor_elem)),
            "anchors_broken": int(len(md.anchor_elem) - snap["elem_anchored"].sum()),
            "fragments": counts.tolist(),
            "fragment_masses_kg": masses.tolist(),
            "balls_launched": int(active.sum()),
            "frames": self.frames_done,
            "steps": int(steps),
            "dt": self.dt,
            "steps_per_frame": self.scene.steps_per_frame,
            "stable_dt_estimate_s": md.stable_dt_estimate(),
            "sim_time_s": self.time_s,
            "wall_time_s": self.wall_time_s,
            "settle_time_s": self.settle_time_s,
            "build_phases_s": self.build_phases_s,
            "settle_steps": self.settle_steps,
            "warnings": list(self.warnings),
            "element_steps_per_s": md.n_elements * steps / self.wall_time_s if self.wall_time_s > 0 else 0.0,
            "kinetic_energy_j": e["kinetic_j"],
            "energy_j": e,
            "max_speed_m_s": float(speeds.max()) if len(speeds) else 0.0,
            "debris_enabled": self.debris is not None,
            "debris_events": int(self._debris.events[None]) if self._debris is not None else 0,
            "debris_shed": int(self._debris.count[None]) if self._debris is not None else 0,
            "debris_pieces": self._debris.n_alive() if self._debris is not None else 0,
            "strategy": self.grouping.strategy,
            "map": self.fracture_settings.map or None,
            "levels": self.grouping.top_level,
            "bonds_per_level": self.grouping.bonds_per_level(),
            "hard_elements": None if self.grouping.hard_elements is None else int(self.grouping.hard_elements.sum()),
            "grouping": self.fracture_settings.grouping,
            "shape_iou": self.shape_iou(snap),
            **self._shape_measures(snap),
            "standing_tolerance_m": 2.0 * md.elem_radius,
            **fragment_statistics(counts, masses, self.scene.material.density_kg_m3),
            "arch": self.arch,
            "precision": self.precision,
            "integrator": self.scene.sim.integrator,
            "step_loop": "serial" if self.solver.serial else "parallel",
            "frame_loop_threads": self.solver.threads,
            "neighbour_list_builds": int(self.solver.grid.builds[None]),
            "elements_asleep": int(md.n_elements - self.state.elem_awake.to_numpy().sum()),
            "bond_compactions": int(self.solver.scratch.bond_compactions[None]),
            "bonds_in_loop": int(self.solver.scratch.n_active_bonds[None]),
            "seed": self.scene.sim.seed,
        }
