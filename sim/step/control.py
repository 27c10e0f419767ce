"""Control: what the user sets while a simulation runs, as Taichi fields the kernels read.

Gravity, breaking on/off, the settling drag, sleeping on/off, every bond's strength p_i and level
h_i and every anchor's strength (the grouping writes them: `Simulation.regroup`), and when each
ball slot launches (balls fired). Changing any of these never recompiles a kernel or moves an
element; tell the solver `notify_changed(...)` where the docstring of a setter says so.
"""
import numpy as np
import taichi as ti

from sim.build.model import shot_arrays
from sim.step.state import np_float, padded


@ti.data_oriented
class Control:
    def __init__(self, n_elements: int, bond_capacity: int, n_balls: int):
        self.gravity = ti.Vector.field(3, float, ())      # m/s^2
        self.breaking_enabled = ti.field(ti.i32, ())      # 0 while settling
        self.drag_per_s = ti.field(float, ())             # velocity damping, 1/s, only while settling
        self.sleep_enabled = ti.field(ti.i32, ())         # 0 while settling
        self.bond_strength = ti.field(float, bond_capacity)   # p_i, scales the three breaking limits
        self.bond_level = ti.field(ti.i32, bond_capacity)     # h_i of the grouping
        self.elem_anchor_strength = ti.field(float, n_elements)  # p of each anchor
        self.ball_launch_time = ti.field(float, n_balls)  # s; inf: never (an empty slot)
        self.debris_feed = ti.field(ti.i32, ())  # 1: the step records contact energies (fine debris)
        self.bond_capacity = bond_capacity
        self.shots_used = 0          # ball slots used (the scene's shots, then fired balls)

    def reset(self, scene):
        """The scene's gravity and shots, breaking and sleeping on, no drag. Strengths are kept."""
        g = [float(x) for x in scene.sim.gravity_m_s2]
        self._reset(*g, shot_arrays(scene)["launch_time"].astype(np_float()))
        self.shots_used = len(scene.shots)
        self.debris_feed_on = False  # the simulation turns it on with its debris (never while settling)

    @property
    def debris_feed_on(self) -> bool:
        """Whether the step records collision energies for fine debris: a run-time switch (as a
        compile-time one it cost a second step kernel, ~1 s, in every run with debris)."""
        return bool(self.debris_feed[None])

    @debris_feed_on.setter
    def debris_feed_on(self, on: bool):
        self.debris_feed[None] = int(bool(on))

    @ti.kernel
    def _reset(self, gx: float, gy: float, gz: float, launch_time: ti.types.ndarray()):
        self.gravity[None] = ti.Vector([gx, gy, gz])
        self.breaking_enabled[None] = 1
        self.drag_per_s[None] = 0.0
        self.sleep_enabled[None] = 1
        for k in range(self.ball_launch_time.shape[0]):
            self.ball_launch_time[k] = launch_time[k]

    def set_strengths(self, strength: np.ndarray, level: np.ndarray | None = None,
                      anchor_strength: np.ndarray | None = None):
        """New p_i (and levels, and anchor strengths); padding slots past the bonds get p = 1.
        What is None is kept."""
        f = np_float()
        keep = np.zeros(0, np.int32)
        self._set(padded(strength, self.bond_capacity, f, fill=1.0),
                  keep if level is None else padded(level, self.bond_capacity, np.int32),
                  np.zeros(0, f) if anchor_strength is None else np.asarray(anchor_strength, dtype=f))

    @ti.kernel
    def _set(self, strength: ti.types.ndarray(), level: ti.types.ndarray(), anchor: ti.types.ndarray()):
        for m in range(self.bond_capacity):
            self.bond_strength[m] = strength[m]
            if level.shape[0] > 0:
                self.bond_level[m] = level[m]
        for i in range(anchor.shape[0]):
            self.elem_anchor_strength[i] = anchor[i]

    def strengths(self, n_bonds: int):
        """(p_i, h_i) as numpy arrays, without the padding slots."""
        return self.bond_strength.to_numpy()[:n_bonds], self.bond_level.to_numpy()[:n_bonds]
