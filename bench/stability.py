"""Numerical stability: the largest stable time step against the engine's bound 2 / omega_max, and
stress cases. Writes bench/results/stability.json and docs/img/stability_dt.png.

    python bench/stability.py [--quick]

Largest stable dt: a 120-element wall hit by a 15 m/s ball, 0.1 s simulated, at bond and contact
stiffness x 0.25 ... x 16; a time step is stable when the run stays healthy (finite, no element
faster than `Simulation.speed_limit_m_s`) and the total energy never exceeds what it started with
plus the ball's kinetic energy (5 % slack). Bisection on log(dt) between the bound and 16 x it.
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from sim import load_scene  # noqa: E402
from sim.build.model import ball_mass_inertia  # noqa: E402
from bench.results_io import figure, machine, save_figure, save_results  # noqa: E402
from sim.build.model import build_model  # noqa: E402
from sim.simulation import Simulation, SimulationDiverged  # noqa: E402

TINY = ROOT / "tests" / "scenes" / "tiny_wall.toml"
K_DEFAULT = 1.0e6  # N/m, bond and contact stiffness of the default material


def stiff(factor):
    k = K_DEFAULT * factor
    return [f"material.bond_stiffness_n_m={k!r}", f"material.contact_stiffness_n_m={k!r}",
            f"floor.stiffness_n_m={k!r}"]


def run_is_stable(overrides, dt, seconds=0.1, frame_hz=200.0):
    """(stable, reason, max energy ratio) of one run at time step dt."""
    scene = load_scene(TINY, overrides + [f"sim.dt_s={dt!r}", "sim.allow_unstable_dt=true",
                                          f"sim.frame_rate_hz={frame_hz!r}"])
    sim = Simulation.from_scene(scene)
    shot = scene.shots[0]
    ball_mass, _ = ball_mass_inertia(shot.radius_m, shot.density_kg_m3)
    budget = sim.energies()["total_j"] + 0.5 * ball_mass * float(np.dot(shot.velocity_m_s, shot.velocity_m_s))
    worst = 0.0
    for _ in range(int(round(seconds * frame_hz))):
        sim.step_frame()
        try:
            sim.check_health()
        except SimulationDiverged as exc:
            return False, str(exc).split(":")[0], worst
        e = sim.energies()["total_j"]
        worst = max(worst, e / budget)
        if e > 1.05 * budget:
            return False, "energy grew", worst
    return True, "", worst


def largest_stable_dt(overrides, bound, iterations=6):
    lo, hi = bound, 16.0 * bound
    if not run_is_stable(overrides, lo)[0]:
        return None
    if run_is_stable(overrides, hi)[0]:
        return hi
    for _ in range(iterations):
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if run_is_stable(overrides, mid)[0] else (lo, mid)
    return lo


def stress_cases(quick):
    cases = {
        "ball 1 m/s": ["shots[0].velocity_m_s=[0, 0, -1]"],
        "ball 15 m/s": [],
        "ball 50 m/s": ["shots[0].velocity_m_s=[0, 0, -50]"],
        "ball 200 m/s": ["shots[0].velocity_m_s=[0, 0, -200]"],
        "ball 1000 x heavier": ["shots[0].density_kg_m3=7.8e6", "shots[0].velocity_m_s=[0, 0, -30]"],
        "all brittle (p = 1e-6)": ['fracture.strategy="uniform"', "fracture.uniform_strength=1e-6"],
        "all hard (p = 1e6)": ['fracture.strategy="uniform"', "fracture.uniform_strength=1e6"],
    }
    out = []
    for name, overrides in cases.items():
        # the automatic step, as a user gets it: it sub-steps for a fast ball, where the scene's
        # fixed 35 us is refused (a 200 m/s ball would move 0.4 r per step: tunnelling)
        sim = Simulation.from_scene(load_scene(TINY, ["sim.dt_s=0"] + overrides))
        t0 = time.perf_counter()
        status = "ok"
        for _ in range(6 if quick else 30):
            sim.step_frame()
            try:
                sim.check_health()
            except SimulationDiverged as exc:
                status = str(exc)[:80]
                break
        s = sim.summary()
        out.append({"case": name, "status": status, "frames": sim.frames_done, "max_speed_m_s": s["max_speed_m_s"],
                    "speed_limit_m_s": sim.speed_limit_m_s(), "bonds_broken": s["bonds_broken"],
                    "bonds": s["bonds"], "wall_s": time.perf_counter() - t0})
        print(f"  {name:24s} {status:4s} max speed {s['max_speed_m_s']:8.2f} m/s, "
              f"{s['bonds_broken']}/{s['bonds']} bonds broken", flush=True)
    return out


def closed_system_drift(steps):
    """Total energy drift of the 120-element wall with no damping, gravity, floor, anchors or balls,
    set vibrating by a random initial velocity field: |E - E0| / E0, worst over the run."""
    overrides = ["material.bond_damping_n_s_m=0.0", "material.contact_damping_normal_n_s_m=0.0",
                 "material.contact_damping_tangential_n_s_m=0.0", "floor.enabled=false", "wall.anchor_height_m=0.0",
                 "sim.gravity_m_s2=[0, 0, 0]", "shots[0].time_s=1e9", "sim.precision=\"f64\""]
    sim = Simulation.from_scene(load_scene(TINY, overrides))
    rng = np.random.default_rng(1)
    sim.state.elem_vel.from_numpy(rng.normal(0.0, 0.01, (sim.model.n_elements, 3)))
    sim.notify_changed("velocities")
    e0 = sim.energies()["total_j"]
    worst, chunk = 0.0, max(1, steps // 200)
    for _ in range(steps // chunk):
        sim.step(chunk)
        worst = max(worst, abs(sim.energies()["total_j"] - e0) / e0)
    return {"steps": sim.state.steps, "dt_s": sim.dt, "worst_relative_energy_error": worst,
            "bonds_broken": sim.summary()["bonds_broken"]}


def plot(rows, path):
    k = [r["stiffness_factor"] * K_DEFAULT for r in rows]
    fig, ax = figure(figsize=(6, 4))
    ax.loglog(k, [r["bound_s"] for r in rows], "k--", label="engine bound 2/omega_max")
    ax.loglog(k, [r["largest_stable_s"] or np.nan for r in rows], "o-", label="largest stable dt (measured)")
    ax.set_xlabel("bond and contact stiffness (N/m)")
    ax.set_ylabel("time step (s)")
    ax.set_title("120-element wall, 15 m/s ball, 0.1 s")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    save_figure(fig, path)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="two stiffnesses, short stress runs (a smoke test)")
    args = ap.parse_args(argv)
    factors = [1.0, 4.0] if args.quick else [0.25, 1.0, 4.0, 16.0]
    rows = []
    print("largest stable time step:", flush=True)
    for f in factors:
        bound = build_model(load_scene(TINY, stiff(f)), with_cells=False).stable_dt_estimate()
        t0 = time.perf_counter()
        best = largest_stable_dt(stiff(f), bound, iterations=3 if args.quick else 6)
        rows.append({"stiffness_factor": f, "bound_s": bound, "largest_stable_s": best,
                     "ratio": best / bound if best else None, "search_s": time.perf_counter() - t0})
        print(f"  k x {f:5g}: bound {bound:.3g} s, largest stable {best if best is None else f'{best:.3g}'} s "
              f"({rows[-1]['ratio'] or 0:.2f} x the bound)", flush=True)
    print("stress cases:", flush=True)
    stress = stress_cases(args.quick)
    drift = closed_system_drift(10_000 if args.quick else 100_000)
    print(f"closed undamped system: {drift}", flush=True)
    out = {"machine": machine(),
           "dt": rows, "stress": stress, "closed_system": drift}
    save_results("stability", out)
    plot(rows, ROOT / "docs" / "img" / "stability_dt.png")
    print("wrote bench/results/stability.json and docs/img/stability_dt.png")


if __name__ == "__main__":
    main()
