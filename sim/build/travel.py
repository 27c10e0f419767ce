"""No tunnelling: how far the fastest body may move in one step, and the time step that keeps it there.

Contacts are springs found by neighbour lists; a body that moves a good part of a radius in one
step overshoots into its neighbour before the spring pushes back (an absurd impulse), and one that
moves a whole diameter passes through without ever touching it (a 1e5 m/s ball crossed the wall
with no bond broken). The rule: per step, no ball or element moves more than
`sim.max_step_travel_radii` x the smallest radius in the scene (element or ball).

The fastest element is not known before the run; a light body struck by a heavy one leaves at up to
twice the striker's speed, so elements are counted at 2 x the fastest ball (or their own initial
speed). The automatic step is shortened to keep the rule (more steps per frame: sub-stepping); a
requested `sim.dt_s` that breaks it, or a speed that would need more than `sim.max_steps_per_frame`
steps per frame, is refused with what to change.
"""
from __future__ import annotations

import math

import numpy as np

from sim.scene.spec import Scene, SceneError

STRUCK_SPEED_FACTOR = 2.0  # an element struck by a much heavier ball leaves at up to 2 x its speed


def round_down(x: float) -> str:
    """x rounded down to 3 significant digits: a limit offered to the user must itself pass."""
    exponent = math.floor(math.log10(x)) - 2
    return f"{math.floor(x / 10.0 ** exponent) * 10.0 ** exponent:.6g}"


def fastest_speed(scene: Scene, elem_vel0: np.ndarray) -> tuple[float, str]:
    """(speed scale, m/s; the scene key it comes from): 2 x the fastest shot, or the fastest
    initial element velocity if that is larger."""
    speed, key = 0.0, ""
    for i, shot in enumerate(scene.shots):
        v = STRUCK_SPEED_FACTOR * float(np.linalg.norm(shot.velocity_m_s))
        if v > speed:
            speed, key = v, f"shots[{i}].velocity_m_s"
    v = float(np.linalg.norm(elem_vel0, axis=1).max(initial=0.0))
    if v > speed:
        speed, key = v, "elements.velocities_m_s"
    return speed, key


def smallest_radius(scene: Scene, elem_radius: float) -> float:
    return min([elem_radius] + [shot.radius_m for shot in scene.shots])


def _longest_step(scene: Scene, speed: float, radius: float) -> float:
    return float("inf") if speed <= 0.0 else scene.sim.max_step_travel_radii * radius / speed


def travel_dt(scene: Scene, elem_radius: float, elem_vel0: np.ndarray) -> float:
    """The longest step keeping the fastest body within max_step_travel_radii x the smallest
    radius (inf when nothing moves)."""
    return _longest_step(scene, fastest_speed(scene, elem_vel0)[0], smallest_radius(scene, elem_radius))


def max_fire_speed(scene: Scene, elem_radius: float, ball_radius_m: float) -> float:
    """Fastest ball (m/s) the built scene's step takes without breaking the travel rule."""
    radius = min(ball_radius_m, smallest_radius(scene, elem_radius))
    return scene.sim.max_step_travel_radii * radius / (STRUCK_SPEED_FACTOR * scene.dt)


def _fastest(scene: Scene, elem_radius: float, elem_vel0: np.ndarray):
    """(speed scale, its key, smallest radius, longest step, words for the fastest body)."""
    speed, key = fastest_speed(scene, elem_vel0)
    ball = key.startswith("shots")
    what = (f"a ball at {speed / STRUCK_SPEED_FACTOR:.4g} m/s (the elements it strikes: up to {speed:.4g} m/s)"
            if ball else f"an element at {speed:.4g} m/s")
    radius = smallest_radius(scene, elem_radius)
    return speed, key, radius, _longest_step(scene, speed, radius), what


def check_reachable(scene: Scene, elem_radius: float, elem_vel0: np.ndarray, source: str):
    """Refuse speeds that would need more than max_steps_per_frame steps per frame (whatever
    dt_s says): they cannot be sub-stepped at any sensible cost. Raises SceneError."""
    sim = scene.sim
    speed, key, radius, need, what = _fastest(scene, elem_radius, elem_vel0)
    steps_needed = 1.0 / (sim.frame_rate_hz * need)
    if speed > 0.0 and steps_needed > sim.max_steps_per_frame:
        fastest = sim.max_step_travel_radii * radius * sim.frame_rate_hz * sim.max_steps_per_frame
        if key.startswith("shots"):
            fastest /= STRUCK_SPEED_FACTOR
        raise SceneError(
            f"{what} would tunnel: keeping it within sim.max_step_travel_radii = {sim.max_step_travel_radii:g} x "
            f"{radius:.4g} m per step needs dt <= {round_down(need)} s, {steps_needed:.3g} steps per frame, more than "
            f"sim.max_steps_per_frame = {sim.max_steps_per_frame}; lower the speed to at most {round_down(fastest)} m/s "
            f"(or raise sim.max_steps_per_frame)", source, key)


def check_step_travel(scene: Scene, elem_radius: float, elem_vel0: np.ndarray, source: str):
    """Refuse a resolved scene whose step lets the fastest body move too far. Raises SceneError."""
    speed, _, radius, need, what = _fastest(scene, elem_radius, elem_vel0)
    if speed > 0.0 and scene.dt > need * (1.0 + 1e-9):
        raise SceneError(
            f"{what} moves {speed * scene.dt:.3g} m per step of {scene.dt:.4g} s, more than sim.max_step_travel_radii "
            f"= {scene.sim.max_step_travel_radii:g} x {radius:.4g} m (it would overshoot into or pass through what it "
            f"hits); set sim.dt_s <= {round_down(need)} s, or 0 for the automatic step, which sub-steps to keep it",
            source, "sim.dt_s")
