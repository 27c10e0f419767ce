"""State: only what a step changes, as Taichi fields (the MuJoCo mjData / Warp State of a run).

Positions, orientations, velocities and spins of the elements and of the balls in flight (with the
balls' size and mass: a ball in flight is a body of the state), the forces of the last step
(Verlet's first half kick needs them), which bonds and anchors still hold and when and why the
others broke, sleeping, and the time. Everything that does not change during a run is in
`sim.step.model_fields.ModelFields`; what the user sets while it runs in `sim.step.control.Control`;
the Solver's scratch (grid, neighbour lists, bond loop list) in `sim.step.solver.Scratch`.

`save()` / `load()` / `copy_from()` make States interchangeable: after loading, tell the solver
`notify_changed("all")`. Fields use the runtime's default float type (`sim.step.runtime`).
"""
from __future__ import annotations

import numpy as np
import taichi as ti

from sim.build.bonds import CRITERIA  # noqa: F401  (re-exported: the codes of bond_broken_by)
from sim.build.model import Model, shot_arrays


def np_float():
    """numpy float type of the Taichi runtime's default float."""
    return np.float64 if ti.lang.impl.get_runtime().default_fp == ti.f64 else np.float32


@ti.data_oriented
class State:
    # everything here is saved by `save` (the 0-D fields as scalars)
    FIELDS = ("elem_pos", "elem_vel", "elem_quat", "elem_omega", "elem_force", "elem_torque",
              "bond_intact", "bond_broken_by", "bond_broken_time", "bond_break_energy",
              "elem_anchored", "ball_pos", "ball_vel", "ball_quat", "ball_omega", "ball_force", "ball_torque",
              "ball_radius", "ball_inv_mass", "ball_inv_inertia", "ball_active",
              "elem_contact_peak", "elem_awake", "elem_wake", "elem_still_steps", "time", "step_index")

    def __init__(self, n_elements: int, bond_capacity: int, n_balls: int):
        n, mb, b = n_elements, bond_capacity, n_balls
        self.n_elements, self.bond_capacity, self.n_balls = n, mb, b
        self.elem_pos = ti.Vector.field(3, float, n)
        self.elem_vel = ti.Vector.field(3, float, n)
        self.elem_quat = ti.Vector.field(4, float, n)
        self.elem_omega = ti.Vector.field(3, float, n)
        self.elem_force = ti.Vector.field(3, float, n)
        self.elem_torque = ti.Vector.field(3, float, n)
        self.bond_intact = ti.field(ti.i32, mb)
        self.bond_broken_by = ti.field(ti.i32, mb)     # sim.build.bonds.CRITERIA code, 0 while intact
        self.bond_broken_time = ti.field(float, mb)    # s, inf while intact
        self.bond_break_energy = ti.field(float, mb)   # spring energy the bond held when it broke, J (debris)
        self.elem_anchored = ti.field(ti.i32, n)       # 1 while tied to its initial point (the foundation)
        self.ball_pos = ti.Vector.field(3, float, b)
        self.ball_vel = ti.Vector.field(3, float, b)
        self.ball_quat = ti.Vector.field(4, float, b)
        self.ball_omega = ti.Vector.field(3, float, b)
        self.ball_force = ti.Vector.field(3, float, b)
        self.ball_torque = ti.Vector.field(3, float, b)
        self.ball_radius = ti.field(float, b)
        self.ball_inv_mass = ti.field(float, b)
        self.ball_inv_inertia = ti.field(float, b)
        self.ball_active = ti.field(ti.i32, b)         # 1 once launched (Control.ball_launch_time passed)
        # fine debris (sim.step.debris): while the debris feed is on, each element's peak contact
        # spring energy since it last shed, J
        self.elem_contact_peak = ti.field(float, n)
        # sleeping (sim.sleep): 1 = integrated; elem_wake collects this step's wake-ups
        self.elem_awake = ti.field(ti.i32, n)
        self.elem_wake = ti.field(ti.i32, n)
        self.elem_still_steps = ti.field(ti.i32, n)
        self.time = ti.field(float, ())
        self.step_index = ti.field(ti.i32, ())  # i32: software Vulkan has no 64-bit integers
        self.steps = 0  # steps taken (host count, for summaries)
        self.n_bonds = 0  # the model's bonds: slots past it are padding (see Workspace) and never hold

    def reset(self, model: Model, bond_count: int):
        """The packed wall at rest, every bond and anchor intact, the scene's balls not yet launched."""
        f = np_float()
        n, mb = self.n_elements, self.bond_capacity
        self.elem_pos.from_numpy(model.elem_pos0.astype(f))
        self.elem_vel.from_numpy(model.elem_vel0.astype(f))
        self.elem_omega.from_numpy(model.elem_omega0.astype(f))
        self.elem_quat.from_numpy(np.tile(np.array([1.0, 0.0, 0.0, 0.0], f), (n, 1)))
        self.elem_force.fill(0.0)
        self.elem_torque.fill(0.0)
        intact = np.zeros(mb, dtype=np.int32)
        intact[:bond_count] = 1  # the padding slots past the model's bonds never hold
        self.n_bonds = bond_count
        self.bond_intact.from_numpy(intact)
        self.bond_broken_by.fill(0)
        self.bond_broken_time.fill(np.inf)
        self.bond_break_energy.fill(0.0)
        anchored = np.zeros(n, dtype=np.int32)
        anchored[model.anchor_elem] = 1
        self.elem_anchored.from_numpy(anchored)
        shots = shot_arrays(model.scene)
        self.ball_pos.from_numpy(shots["pos"].astype(f))
        self.ball_vel.from_numpy(shots["vel"].astype(f))
        self.ball_quat.from_numpy(np.tile(np.array([1.0, 0.0, 0.0, 0.0], f), (self.n_balls, 1)))
        self.ball_omega.fill(0.0)
        self.ball_force.fill(0.0)
        self.ball_torque.fill(0.0)
        self.ball_radius.from_numpy(shots["radius"].astype(f))
        self.ball_inv_mass.from_numpy((1.0 / shots["mass"]).astype(f))
        self.ball_inv_inertia.from_numpy((1.0 / shots["inertia"]).astype(f))
        self.ball_active.fill(0)
        self.elem_contact_peak.fill(0.0)
        self.elem_awake.fill(1)
        self.elem_wake.fill(0)
        self.elem_still_steps.fill(0)
        self.time[None] = 0.0
        self.step_index[None] = 0
        self.steps = 0

    def place_ball(self, slot: int, position, velocity, radius_m: float, mass_kg: float, inertia_kg_m2: float):
        """Put a ball, not yet launched, into a slot (its launch time is the Control's)."""
        self.ball_active[slot] = 0
        self.ball_pos[slot] = list(map(float, position))
        self.ball_vel[slot] = list(map(float, velocity))
        self.ball_quat[slot] = [1.0, 0.0, 0.0, 0.0]
        self.ball_omega[slot] = [0.0, 0.0, 0.0]
        self.ball_radius[slot] = float(radius_m)
        self.ball_inv_mass[slot] = 1.0 / float(mass_kg)
        self.ball_inv_inertia[slot] = 1.0 / float(inertia_kg_m2)

    # --- interchangeable states ---------------------------------------------------------------
    def save(self) -> dict:
        """Every field as a numpy array (0-D fields as scalars), plus the host step count."""
        out = {name: getattr(self, name).to_numpy() for name in self.FIELDS}
        out["steps"], out["n_bonds"] = self.steps, self.n_bonds
        return out

    def load(self, saved: dict):
        """Restore what `save` returned (from this State or another of the same sizes)."""
        for name in self.FIELDS:
            field, value = getattr(self, name), saved[name]
            if field.shape == ():
                field[None] = value
            else:
                field.from_numpy(np.asarray(value))
        self.steps, self.n_bonds = int(saved["steps"]), int(saved["n_bonds"])

    def copy_from(self, other: "State"):
        self.load(other.save())

    POSE = ("elem_pos", "elem_quat")

    def save_pose(self) -> dict:
        return {name: getattr(self, name).to_numpy() for name in self.POSE}

    def load_pose(self, pose: dict):
        for name in self.POSE:
            getattr(self, name).from_numpy(pose[name])

    def to_numpy(self) -> dict:
        """The dynamic state as numpy arrays (bond arrays without the padding slots)."""
        m = self.n_bonds
        return {
            "time_s": float(self.time[None]),
            "elem_pos": self.elem_pos.to_numpy(), "elem_vel": self.elem_vel.to_numpy(),
            "elem_quat": self.elem_quat.to_numpy(), "elem_omega": self.elem_omega.to_numpy(),
            "bond_intact": self.bond_intact.to_numpy()[:m].astype(bool),
            "bond_broken_by": self.bond_broken_by.to_numpy()[:m],
            "bond_broken_time": self.bond_broken_time.to_numpy()[:m],
            "bond_break_energy": self.bond_break_energy.to_numpy()[:m],
            "elem_anchored": self.elem_anchored.to_numpy().astype(bool),
            "ball_pos": self.ball_pos.to_numpy(), "ball_vel": self.ball_vel.to_numpy(),
            "ball_quat": self.ball_quat.to_numpy(), "ball_omega": self.ball_omega.to_numpy(),
            "ball_active": self.ball_active.to_numpy().astype(bool),
            "ball_radius": self.ball_radius.to_numpy(),
            "ball_mass": 1.0 / self.ball_inv_mass.to_numpy(),
        }
