"""Settling: let a wall come to rest under its own weight before t = 0.

The wall starts from the static solution of its bonds, anchors and the contacts and floor it
presses under gravity (`sim.step.equilibrium`), corrected by one Newton step on the engine's own
forces (`start_from_equilibrium`), then steps with breaking off, sleeping off and a velocity drag,
so what is left of the packing's stresses dies out, for wall.settle_s or until every element is
slower than wall.settle_rest_speed_m_s; that rest state becomes t = 0 and the reference that
breaking is measured from (so a weak bond is not broken by the load it carried when the wall
stood). Balls stay out of it. Returns the settled pose (what a reset goes back to).
"""
from __future__ import annotations

import time

import numpy as np
import taichi as ti

from sim.build.model import Model
from sim.step.control import Control
from sim.step.solver import Solver
from sim.step.state import State, np_float

# The settle ends early once every element is slower than wall.settle_rest_speed_m_s, looked at
# every this many steps (a read-back of the velocities: ~20 ms at 10^6 elements, against ~0.3 s a
# step). A wall started from its static equilibrium is as still at the first look as later, and
# moves faster then, not slower (2 m walls, 2026-12-17, fastest element at 25 / 50 / 100 / 200 steps:
# 10^4: 7.9e-5 / 2.4e-5 / 2.3e-5 / 2.6e-5 m/s; 10^5: 1.1e-4 / 4.4e-5 / 3.0e-5 / 3.0e-5 m/s, under
# the 5e-4 rest speed), so an early look ends no settle sooner than a later one would have; at 100
# the 10^6 wall's settle took ~35 s, at 25 ~9 s
SETTLE_CHECK_STEPS = 25


def settle(model: Model, state: State, control: Control, solver: Solver, phases: dict | None = None) -> tuple[dict | None, int]:
    """Settle the wall in place and start it at rest; returns `state.save_pose()` of the settled
    wall (None when the scene has no wall or no settling: then the packing is the reference) and
    the steps the settle took.
    `phases` gets the seconds of the static solve ("equilibrium") and of the stepping ("settle")."""
    phases = {} if phases is None else phases
    wall, scene = model.scene.wall, model.scene
    if wall is None or wall.settle_s <= 0:
        return None, 0
    launch = control.ball_launch_time.to_numpy()
    control.ball_launch_time.fill(np.inf)  # no ball flies while the wall settles
    control.breaking_enabled[None], control.drag_per_s[None], control.sleep_enabled[None] = 0, wall.settle_drag_per_s, 0
    first = 0
    if model.n_bonds and len(model.anchor_elem):  # start from the static solution
        t0 = time.perf_counter()
        first = start_from_equilibrium(model, state, solver)
        phases["equilibrium"] = time.perf_counter() - t0
    solver.notify_changed("positions")
    t0 = time.perf_counter()
    steps, done = max(1, round(wall.settle_s / scene.dt)), first
    while done < steps:
        chunk = min(SETTLE_CHECK_STEPS - done % SETTLE_CHECK_STEPS, steps - done)  # looks on multiples
        solver.step(chunk)
        done += chunk
        if wall.settle_rest_speed_m_s > 0 and at_rest(state, model.elem_radius, wall.settle_rest_speed_m_s):
            break
    ti.sync()  # steps may still be queued (no rest test, or a GPU): time them whole
    phases["settle"] = time.perf_counter() - t0
    state.elem_vel.fill(0.0)
    state.elem_omega.fill(0.0)
    solver.capture_reference()
    control.breaking_enabled[None], control.drag_per_s[None], control.sleep_enabled[None] = 1, 0.0, 1
    control.ball_launch_time.from_numpy(launch)
    state.time[None], state.step_index[None], state.steps = 0.0, 0, 0
    start_at_rest(scene, state, solver)
    return state.save_pose(), done


def start_from_equilibrium(model: Model, state: State, solver: Solver) -> int:
    """Put the wall in its static equilibrium (sim/step/equilibrium.py), then take one Newton step
    on the engine's own forces: the linear solve leaves what is second order in the rotations
    (up to 3e-3 rad on the 10^5 wall: torques of 0.15 N x r on one element in a hundred, which
    rang on for hundreds of settle steps). The step is kept only where it lowers the forces: on a
    12 m wall (3 x 10^5 elements) it raised their 99th percentile from 0.59 to 15 N: such a wall is
    past its self-weight buckling height (sim.step.equilibrium.self_weight_buckling_height, kept in
    model.info), and the step follows the buckling mode (up to 4.7 cm on a 1 x 6 m wall). Returns the
    steps taken (the two that measured the forces)."""
    from sim.step.equilibrium import StaticSolve, rotvec_to_quat, self_weight_buckling_height
    solve = StaticSolve(model, model.scene.sim.gravity_m_s2)
    model.info["buckling_height_m"] = self_weight_buckling_height(model, solve.u)  # Simulation.warnings
    r = model.elem_radius

    def put(u, theta):
        state.elem_pos.from_numpy((model.elem_pos0 + u).astype(state.np_position))
        state.elem_quat.from_numpy(rotvec_to_quat(theta).astype(np_float()))
        state.elem_vel.fill(0.0)
        state.elem_omega.fill(0.0)
        solver.notify_changed("positions")

    def forces():  # from rest, one step measures the pose's forces (it moves ~dt^2 a / 2: 1e-9 m)
        solver.step(1)
        force = state.elem_force.to_numpy().astype(np.float64)
        torque = state.elem_torque.to_numpy().astype(np.float64)
        return force, torque, float(np.sum(force ** 2) + np.sum(torque ** 2) / (r * r))

    put(solve.u, solve.theta)
    force, torque, before = forces()
    du, dtheta = solve.correction(force, torque)
    put(solve.u + du, solve.theta + dtheta)  # the rotations' composition differs by ~theta dtheta / 2
    if not forces()[2] < before:
        put(solve.u, solve.theta)
    state.elem_vel.fill(0.0)
    state.elem_omega.fill(0.0)
    return 2


def at_rest(state: State, radius_m: float, still_m_s: float) -> bool:
    """Whether every element moves and spins (at its surface) slower than `still_m_s` (the sleep
    test's speeds, read back; the steps queued before are finished by the read)."""
    v, w = state.elem_vel.to_numpy(), state.elem_omega.to_numpy()
    still2 = still_m_s * still_m_s
    return bool((v * v).sum(axis=1).max(initial=0.0) < still2
                and (w * w).sum(axis=1).max(initial=0.0) * radius_m * radius_m < still2)


def start_at_rest(scene, state: State, solver: Solver):
    """The settled wall is at rest (at equilibrium, velocities zeroed): with sleeping on it starts
    asleep and wakes where it is disturbed."""
    solver.notify_changed("positions")  # the settled (or reloaded) pose: fresh neighbour lists
    if scene.sim.sleep:
        state.elem_awake.fill(0)
        state.elem_force.fill(0.0)
        state.elem_torque.fill(0.0)
