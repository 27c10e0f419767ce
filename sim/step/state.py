"""State: the Taichi fields of one simulation, allocated once the model's sizes are known.

Static per-element / per-bond data (masses, rest geometry, adjacency) is uploaded here too, so the
kernels read everything from fields. Fields are created with the runtime's default float type,
which `sim.step.runtime.init_taichi` sets from the scene's precision.
"""
from __future__ import annotations

import numpy as np
import taichi as ti

from sim.build.model import Model, shot_arrays

from sim.build.bonds import CRITERIA  # noqa: F401  (re-exported: the codes of bond_broken_by)


# Spheres of radius r whose centres lie within 2r + skin (skin <= r) of a centre: at most
# 0.74 x ((3r + r) / r)^3 ~ 47 by packing density, ~28 for the default skin; 48 never overflows
# without deep overlaps (an overflow is counted in nbr_overflow and reported by check_health)
NEIGHBOUR_CAPACITY = 48


def _next_pow2(n: int) -> int:
    return 1 << max(6, int(n - 1).bit_length())


@ti.data_oriented
class State:
    def __init__(self, model: Model):
        self.model = model
        n, m, b = model.n_elements, model.n_bonds, model.scene.sim.max_balls
        self.n_elements, self.n_bonds, self.n_balls = n, m, b
        self.n_buckets = _next_pow2(2 * n)
        # dynamic element state
        self.elem_pos = ti.Vector.field(3, float, n)
        self.elem_vel = ti.Vector.field(3, float, n)
        self.elem_quat = ti.Vector.field(4, float, n)
        self.elem_omega = ti.Vector.field(3, float, n)
        self.elem_force = ti.Vector.field(3, float, n)
        self.elem_torque = ti.Vector.field(3, float, n)
        # static element data
        self.elem_inv_mass = ti.field(float, n)
        self.elem_inv_inertia = ti.field(float, n)
        # bonds (at least one slot: Taichi fields cannot be empty; loops run over n_bonds)
        mb = max(m, 1)
        self.bond_pairs = ti.Vector.field(2, ti.i32, mb)
        self.bond_attach_a = ti.Vector.field(3, float, mb)
        self.bond_attach_b = ti.Vector.field(3, float, mb)
        self.bond_rest_length = ti.field(float, mb)
        self.bond_strength = ti.field(float, mb)
        self.bond_level = ti.field(ti.i32, mb)
        self.bond_intact = ti.field(ti.i32, mb)
        self.bond_broken_by = ti.field(ti.i32, mb)
        self.bond_broken_time = ti.field(float, mb)
        self.bond_break_energy = ti.field(float, mb)  # spring energy the bond held when it broke, J (debris)
        self.bond_force_a = ti.Vector.field(3, float, mb)    # force on the first end; the second gets minus it
        self.bond_torque_a = ti.Vector.field(3, float, mb)
        self.bond_torque_b = ti.Vector.field(3, float, mb)
        # the bond loop runs over bond_active[:n_active_bonds], the intact bonds in index order
        # (plus those broken since the last compaction, which sim.bond_compaction bounds)
        self.bond_active = ti.field(ti.i32, mb)
        self.n_active_bonds = ti.field(ti.i32, ())
        self.bonds_broken_pending = ti.field(ti.i32, ())  # broken since the last compaction
        self.bond_compactions = ti.field(ti.i32, ())      # compactions so far (benchmarks and tests)
        # anchors: 1 while an element is tied to its initial point (the wall's foundation)
        self.elem_anchored = ti.field(ti.i32, n)
        self.elem_anchor_point = ti.Vector.field(3, float, n)
        self.elem_anchor_ref = ti.Vector.field(3, float, n)     # breaking reference of the anchors
        self.elem_anchor_strength = ti.field(float, n)          # p of each anchor (the grouping sets it)
        # breaking reference of each bond (see Simulation.settle): strain, body-frame directions, twist
        self.bond_ref_strain = ti.field(float, mb)
        self.bond_ref_dir_a = ti.Vector.field(3, float, mb)
        self.bond_ref_dir_b = ti.Vector.field(3, float, mb)
        self.bond_ref_twist = ti.field(float, mb)
        self.adj_offset = ti.field(ti.i32, n + 1)
        self.adj_bond = ti.field(ti.i32, max(2 * m, 1))
        self.adj_side = ti.field(ti.i32, max(2 * m, 1))
        # balls
        self.ball_pos = ti.Vector.field(3, float, b)
        self.ball_vel = ti.Vector.field(3, float, b)
        self.ball_quat = ti.Vector.field(4, float, b)
        self.ball_omega = ti.Vector.field(3, float, b)
        self.ball_force = ti.Vector.field(3, float, b)
        self.ball_torque = ti.Vector.field(3, float, b)
        self.ball_radius = ti.field(float, b)
        self.ball_inv_mass = ti.field(float, b)
        self.ball_inv_inertia = ti.field(float, b)
        self.ball_launch_time = ti.field(float, b)
        self.ball_active = ti.field(ti.i32, b)
        # hashed uniform grid (counting sort by bucket)
        self.elem_cell = ti.Vector.field(3, ti.i32, n)
        self.elem_bucket = ti.field(ti.i32, n)
        self.bucket_count = ti.field(ti.i32, self.n_buckets)
        self.bucket_start = ti.field(ti.i32, self.n_buckets)
        self.bucket_cursor = ti.field(ti.i32, self.n_buckets)
        self.sorted_elem = ti.field(ti.i32, n)
        # Verlet neighbour lists: each element's neighbours within contact range + skin when the
        # grid was last built; valid until some element has moved half the skin since
        self.nbr_capacity = NEIGHBOUR_CAPACITY
        self.nbr_count = ti.field(ti.i32, n)
        self.nbr_list = ti.field(ti.i32, (n, NEIGHBOUR_CAPACITY))
        self.pos_at_build = ti.Vector.field(3, float, n)
        self.max_drift2 = ti.field(float, ())   # largest squared move since the build, m^2
        self.grid_stale = ti.field(ti.i32, ())  # 1: rebuild grid and lists before the next forces
        self.grid_builds = ti.field(ti.i32, ())  # rebuilds so far (benchmarks and tests)
        self.nbr_overflow = ti.field(ti.i32, ())  # most neighbours an element had beyond capacity
        # scalars the user may change while running (0-D fields: read by kernels at run time)
        self.time = ti.field(float, ())
        self.step_index = ti.field(ti.i32, ())  # i32: software Vulkan has no 64-bit integers
        self.gravity = ti.Vector.field(3, float, ())
        self.breaking_enabled = ti.field(ti.i32, ())
        self.drag_per_s = ti.field(float, ())    # velocity damping, used only while settling
        # fine debris (sim/step/debris.py): while debris_feed_on the step kernel (a variant compiled with
        # it) records each element's peak contact spring energy, J, which the debris kernel reads
        self.debris_feed_on = False
        self.elem_contact_peak = ti.field(float, n)
        # sleeping (sim.sleep): 1 = integrated; elem_wake collects this step's wake-ups
        self.elem_awake = ti.field(ti.i32, n)
        self.elem_wake = ti.field(ti.i32, n)
        self.elem_still_steps = ti.field(ti.i32, n)
        self.sleep_enabled = ti.field(ti.i32, ())  # 0 while settling
        self.steps = 0
        self.reset()

    def reset(self):
        """Back to the initial packed wall (no re-packing); bond strengths and levels are kept."""
        md, sc = self.model, self.model.scene
        n = self.n_elements
        self.elem_pos.from_numpy(md.elem_pos0.astype(self._np_float))
        self.elem_vel.from_numpy(md.elem_vel0.astype(self._np_float))
        self.elem_omega.from_numpy(md.elem_omega0.astype(self._np_float))
        self.elem_quat.from_numpy(np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)).astype(self._np_float))
        self.elem_inv_mass.from_numpy((1.0 / md.elem_mass).astype(self._np_float))
        self.elem_inv_inertia.from_numpy((1.0 / md.elem_inertia).astype(self._np_float))
        if self.n_bonds:
            self.bond_pairs.from_numpy(md.bond_pairs.astype(np.int32))
            self.bond_attach_a.from_numpy(md.bond_attach[:, 0].astype(self._np_float))
            self.bond_attach_b.from_numpy(md.bond_attach[:, 1].astype(self._np_float))
            self.bond_rest_length.from_numpy(md.bond_rest_length.astype(self._np_float))
            self.bond_strength.from_numpy(md.bond_strength.astype(self._np_float))
            self.bond_level.from_numpy(md.bond_level.astype(np.int32))
            self.bond_ref_strain.fill(0.0)
            self.bond_ref_dir_a.from_numpy(md.bond_attach[:, 0].astype(self._np_float))
            self.bond_ref_dir_b.from_numpy(md.bond_attach[:, 1].astype(self._np_float))
            self.bond_ref_twist.fill(0.0)
            offset, bond, side = md.adjacency
            self.adj_bond.from_numpy(bond.astype(np.int32))
            self.adj_side.from_numpy(side.astype(np.int32))
        self.adj_offset.from_numpy(md.adjacency[0].astype(np.int32))
        anchored = np.zeros(n, dtype=np.int32)
        anchored[md.anchor_elem] = 1
        self.elem_anchored.from_numpy(anchored)
        self.elem_anchor_point.from_numpy(md.elem_pos0.astype(self._np_float))
        self.elem_anchor_ref.from_numpy(md.elem_pos0.astype(self._np_float))
        self.elem_anchor_strength.fill(1.0)
        self.bond_intact.fill(1)
        self.bond_active.from_numpy(np.arange(max(self.n_bonds, 1), dtype=np.int32))
        self.n_active_bonds[None] = self.n_bonds
        self.bonds_broken_pending[None] = 0
        self.bond_compactions[None] = 0
        self.bond_broken_by.fill(0)
        self.bond_broken_time.fill(np.inf)
        self.bond_break_energy.fill(0.0)
        shots = shot_arrays(sc)
        self.ball_pos.from_numpy(shots["pos"].astype(self._np_float))
        self.ball_vel.from_numpy(shots["vel"].astype(self._np_float))
        self.ball_quat.from_numpy(np.tile([1.0, 0.0, 0.0, 0.0], (self.n_balls, 1)).astype(self._np_float))
        self.ball_omega.fill(0)
        self.ball_radius.from_numpy(shots["radius"].astype(self._np_float))
        self.ball_inv_mass.from_numpy((1.0 / shots["mass"]).astype(self._np_float))
        self.ball_inv_inertia.from_numpy((1.0 / shots["inertia"]).astype(self._np_float))
        self.ball_launch_time.from_numpy(shots["launch_time"].astype(self._np_float))
        self.ball_active.fill(0)
        self.shots_used = len(sc.shots)
        self.time[None] = 0.0
        self.step_index[None] = 0
        self.breaking_enabled[None] = 1
        self.drag_per_s[None] = 0.0
        self.elem_contact_peak.fill(0.0)
        self.grid_stale[None] = 1
        self.grid_builds[None] = 0
        self.elem_awake.fill(1)
        self.elem_wake.fill(0)
        self.elem_still_steps.fill(0)
        self.sleep_enabled[None] = 1
        self.nbr_overflow[None] = 0
        self.gravity[None] = sc.sim.gravity_m_s2
        self.steps = 0

    POSE = ("elem_pos", "elem_quat", "elem_anchor_ref", "bond_ref_strain", "bond_ref_dir_a", "bond_ref_dir_b",
            "bond_ref_twist")

    def save_pose(self) -> dict:
        """Positions, orientations and breaking references: what `load_pose` restores."""
        return {name: getattr(self, name).to_numpy() for name in self.POSE}

    def load_pose(self, pose: dict):
        for name in self.POSE:
            getattr(self, name).from_numpy(pose[name])
        self.grid_stale[None] = 1
        self.elem_awake.fill(1)

    @property
    def _np_float(self):
        return np.float64 if ti.lang.impl.get_runtime().default_fp == ti.f64 else np.float32

    def set_strengths(self, strength: np.ndarray, level: np.ndarray | None = None,
                      anchor_strength: np.ndarray | None = None):
        """Write new p_i (and levels, and the anchors' strengths) into the running simulation;
        nothing moves or is reallocated."""
        if anchor_strength is not None:
            self.elem_anchor_strength.from_numpy(np.asarray(anchor_strength, dtype=self._np_float))
        if self.n_bonds:
            self.bond_strength.from_numpy(np.asarray(strength, dtype=self._np_float))
            if level is not None:
                self.bond_level.from_numpy(np.asarray(level, dtype=np.int32))

    def to_numpy(self) -> dict:
        """A snapshot of the dynamic state (and the bond table) as numpy arrays."""
        m = self.n_bonds
        out = {
            "time_s": float(self.time[None]),
            "elem_pos": self.elem_pos.to_numpy(), "elem_vel": self.elem_vel.to_numpy(),
            "elem_quat": self.elem_quat.to_numpy(), "elem_omega": self.elem_omega.to_numpy(),
            "bond_pairs": self.model.bond_pairs.astype(np.int32),
            "bond_intact": self.bond_intact.to_numpy()[:m].astype(bool),
            "bond_broken_by": self.bond_broken_by.to_numpy()[:m],
            "bond_broken_time": self.bond_broken_time.to_numpy()[:m],
            "bond_break_energy": self.bond_break_energy.to_numpy()[:m],
            "bond_strength": self.bond_strength.to_numpy()[:m],
            "bond_level": self.bond_level.to_numpy()[:m],
            "elem_anchored": self.elem_anchored.to_numpy().astype(bool),
            "ball_pos": self.ball_pos.to_numpy(), "ball_vel": self.ball_vel.to_numpy(),
            "ball_quat": self.ball_quat.to_numpy(), "ball_omega": self.ball_omega.to_numpy(),
            "ball_active": self.ball_active.to_numpy().astype(bool),
            "ball_radius": self.ball_radius.to_numpy(),
            "ball_mass": 1.0 / self.ball_inv_mass.to_numpy(),
        }
        return out
