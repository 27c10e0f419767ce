"""Skipping what a scene does not need: each optimisation switched off in turn, timed in one run
against the same scene, as speed-up ratios, with the results it changes. Writes
bench/results/skipping.json and docs/img/skipping.png.

    python bench/skipping.py [--quick] [--big-elements 100000] [--big-steps 600]

Variants (scene overrides; "all on" is the engine's default):
- all on: serial frame-per-launch loop (CPU, small walls), neighbour lists rebuilt only after half a
  skin of motion, sleeping elements, broken bonds compacted out of the bond loop, debris/floor/balls compiled in only when the scene has them;
- parallel loop: one launch per step, loops spread over the cores (sim.step_loop = "parallel");
- no skin: neighbour lists and grid rebuilt whenever anything moved (sim.neighbour_skin_radii = 0);
- no sleeping (sim.sleep = false);
- no compaction: broken bonds stay in the bond loop behind their intact test (sim.bond_compaction = 0);
- nothing skipped: all four off.
Scenes: the default wall (2048 elements, its three shots, debris off so only the stepping is
timed), the first `--seconds` simulated; and a big wall (`--big-elements`, same element size and
packing density as the paper's, gravity off) hit by one ball, `--big-steps` steps from the impact.
Results are compared with the nothing-skipped run: fraction of bonds broken and the largest
fragment's mass fraction (chaotic scenes: see bench/work_precision.py for the seed spread).
"""
from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.results_io import figure, machine, save_figure, save_results  # noqa: E402
from sim import Scene, Shot, SimSpec, WallSpec, load_scene  # noqa: E402
from sim.build.model import build_model  # noqa: E402
from sim.simulation import Simulation  # noqa: E402

VARIANTS = {
    "all on": {},
    "parallel loop": {"step_loop": "parallel"},
    "no skin": {"neighbour_skin_radii": 0.0},
    "no sleeping": {"sleep": False},
    "no compaction": {"bond_compaction": 0.0},
    "nothing skipped": {"step_loop": "parallel", "neighbour_skin_radii": 0.0, "sleep": False, "bond_compaction": 0.0},
}
BASELINE = "nothing skipped"


def outcome(sim) -> dict:
    s = sim.summary()
    masses = np.asarray(s["fragment_masses_kg"])
    return {"bonds_broken_fraction": s["bonds_broken"] / max(1, s["bonds"]),
            "largest_fragment_fraction": float(masses.max() / masses.sum()) if len(masses) else 1.0}


def run_variant(model, name, steps_total, chunk):
    """Time `steps_total` steps of a fresh Simulation of `model` with the variant's overrides."""
    base_sim = model.scene.sim
    model.scene.sim = dataclasses.replace(base_sim, **VARIANTS[name])
    try:
        sim = Simulation(model)
    finally:
        model.scene.sim = base_sim
    sim.step(1)  # compile
    sim.wall_time_s = 0.0
    awake, builds0 = [], int(sim.solver.grid.builds[None])
    done = 0
    while done < steps_total:
        n = min(chunk, steps_total - done)
        sim.step(n)
        done += n
        awake.append(float(sim.state.elem_awake.to_numpy().mean()) if sim.scene.sim.sleep else 1.0)
    row = {"variant": name, "overrides": VARIANTS[name], "steps": steps_total,
           "step_s": sim.wall_time_s / steps_total, "serial_loop": sim.solver.serial,
           "grid_builds": int(sim.solver.grid.builds[None]) - builds0, "mean_awake_fraction": float(np.mean(awake)),
           **outcome(sim)}
    print(f"  {name:20s} {1e3 * row['step_s']:8.3f} ms/step  builds {row['grid_builds']:5d}  "
          f"awake {row['mean_awake_fraction']:.2f}  broken {row['bonds_broken_fraction']:.4f}  "
          f"largest {row['largest_fragment_fraction']:.3f}", flush=True)
    return row


def add_ratios(rows):
    base = next(r for r in rows if r["variant"] == BASELINE)
    for r in rows:
        r["speedup_vs_nothing_skipped"] = base["step_s"] / r["step_s"]
        r["real_time_factor"] = None
    return rows


def default_wall(seconds):
    scene = load_scene(ROOT / "scenes" / "default.toml", ["debris.enabled=false"])
    model = build_model(scene, with_cells=False)
    steps = scene.steps_per_frame * max(1, round(seconds * scene.sim.frame_rate_hz))
    return model, steps, scene.steps_per_frame


def big_wall(elements, settle_s):
    side = math.sqrt(elements / 2048)  # the paper's 2048 elements per m^2 of a 0.08 m thick wall
    shot = Shot(time_s=0.0, position_m=(0.0, 0.5 * side, 0.12), velocity_m_s=(0.0, 0.0, -15.0))
    # gravity off: the static solve under gravity (sparse CG) takes ~7 minutes at 10^5 elements;
    # without load the packed wall is already at rest, settles at once and starts asleep
    scene = Scene(wall=WallSpec(size_m=(side, side, 0.08), elements=elements, settle_s=settle_s), shots=[shot],
                  sim=SimSpec(gravity_m_s2=(0.0, 0.0, 0.0)))
    return build_model(scene, with_cells=False)


def plot(scenes, path):
    fig, axes = figure(1, len(scenes), figsize=(5.5 * len(scenes), 3.6), squeeze=False)
    for ax, sc in zip(axes[0], scenes):
        names = [r["variant"] for r in sc["rows"]]
        ax.barh(names, [r["speedup_vs_nothing_skipped"] for r in sc["rows"]], color="#b5533c")
        ax.axvline(1.0, color="k", lw=0.8)
        ax.set_xlabel("speed-up over nothing skipped (x)")
        ax.set_title(f"{sc['name']} ({sc['elements']} elements)")
        ax.invert_yaxis()
    save_figure(fig, path)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small walls, few steps: checks the script works")
    ap.add_argument("--seconds", type=float, default=0.5, help="simulated seconds of the default wall")
    ap.add_argument("--big-elements", type=int, default=100_000, help="elements of the big wall")
    ap.add_argument("--big-steps", type=int, default=600, help="timed steps of the big wall from the impact")
    ap.add_argument("--out", type=Path, default=None, help="JSON path (default bench/results/skipping.json)")
    args = ap.parse_args(argv)
    if args.quick:
        args.seconds, args.big_elements, args.big_steps = 0.05, 3000, 100
    scenes = []

    t0 = time.perf_counter()
    model, steps, per_frame = default_wall(args.seconds)
    print(f"default wall: {model.n_elements} elements, {steps} steps (built in {time.perf_counter() - t0:.0f} s)")
    rows = add_ratios([run_variant(model, name, steps, per_frame) for name in VARIANTS])
    for r in rows:
        r["real_time_factor"] = model.scene.dt / r["step_s"]
    scenes.append({"name": "default wall", "elements": model.n_elements, "bonds": model.n_bonds,
                   "simulated_s": steps * model.scene.dt, "rows": rows})

    t0 = time.perf_counter()
    model = big_wall(args.big_elements, settle_s=0.002)
    print(f"big wall: {model.n_elements} elements, {model.n_bonds} bonds (built in {time.perf_counter() - t0:.0f} s)")
    rows = add_ratios([run_variant(model, name, args.big_steps, max(1, args.big_steps // 6))
                       for name in ("all on", "no sleeping", "no skin", BASELINE)])
    scenes.append({"name": "big wall, one ball", "elements": model.n_elements, "bonds": model.n_bonds,
                   "simulated_s": args.big_steps * model.scene.dt, "rows": rows})

    out = {"machine": machine(), "arch": "cpu", "quick": args.quick, "scenes": scenes}
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(__import__("json").dumps(out, indent=1))
        png = args.out.with_suffix(".png")
    else:
        save_results("skipping", out)
        png = ROOT / "docs" / "img" / "skipping.png"
    plot(scenes, png)
    for sc in scenes:
        print(f"\n{sc['name']} ({sc['elements']} elements, {sc['simulated_s']:.3g} s simulated)")
        print("| variant | ms/step | speed-up | grid builds | awake | bonds broken | largest fragment |")
        print("|---|---|---|---|---|---|---|")
        for r in sc["rows"]:
            print(f"| {r['variant']} | {1e3 * r['step_s']:.3f} | {r['speedup_vs_nothing_skipped']:.2f}x | "
                  f"{r['grid_builds']} | {r['mean_awake_fraction']:.2f} | {r['bonds_broken_fraction']:.4f} | "
                  f"{r['largest_fragment_fraction']:.3f} |")
    print(f"wrote {args.out or 'bench/results/skipping.json'} and {png}")


if __name__ == "__main__":
    main()
