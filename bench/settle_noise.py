"""How still a settling wall gets: the element speeds while a wall settles from its static
solution, in f32 and f64. Writes bench/results/settle_noise.json.

    python bench/settle_noise.py [--sizes 10000] [--precisions f32,f64] [--settle-s 0.1]

Each run builds a wall of the paper's radius, depth and packing density (as bench/big_wall.py:
wider and taller with the element count), gravity on, puts it in its static equilibrium, then
steps it as the settle does (breaking off, the settle's drag, no sleeping) for --settle-s,
reading every element's speed every 50 steps. In f32 the positions' rounding (one ulp is 2.4e-7 m
at 2 m from the origin) keeps a tall wall jittering at a floor the drag cannot remove; in f64 the
speeds keep decaying. Each size and precision runs in a process of its own.
"""
from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.results_io import save_results, stamped  # noqa: E402

READ_EVERY = 50  # steps between speed readings


def one_run(elements: int, precision: str, settle_s: float) -> dict:
    import numpy as np
    from sim import Scene, SimSpec, WallSpec
    from sim.simulation import Simulation
    side = math.sqrt(elements / 2048.0)  # the paper's 2048 elements per 1 m x 1 m
    # a settle of ~0 s: the build's static solution, then the stepping below as the settle does it
    scene = Scene(wall=WallSpec(size_m=(side, side, 0.08), elements=elements, settle_s=1e-9),
                  sim=SimSpec(precision=precision))
    sim = Simulation.from_scene(scene, arch="cpu")
    state, control, solver = sim.state, sim.control, sim.solver
    start = state.elem_pos.to_numpy().astype(np.float64)
    control.breaking_enabled[None], control.drag_per_s[None], control.sleep_enabled[None] = 0, scene.wall.settle_drag_per_s, 0
    state.elem_awake.fill(1)
    solver.notify_changed("all")
    readings = []
    for done in range(READ_EVERY, max(READ_EVERY, round(settle_s / sim.dt)) + 1, READ_EVERY):
        solver.step(READ_EVERY)
        speed = np.linalg.norm(state.elem_vel.to_numpy().astype(np.float64), axis=1)
        moved = np.abs(state.elem_pos.to_numpy().astype(np.float64) - start).max()
        readings.append({"step": done, "max_m_s": float(speed.max()), "median_m_s": float(np.median(speed)),
                         "p90_m_s": float(np.quantile(speed, 0.9)), "moved_from_static_m": float(moved)})
    return {"elements": sim.model.n_elements, "height_m": side, "precision": precision, "dt_s": sim.dt,
            "sleep_speed_m_s": scene.sim.sleep_speed_m_s, "readings": readings}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", default="10000", help="comma-separated element counts")
    ap.add_argument("--precisions", default="f32,f64")
    ap.add_argument("--settle-s", type=float, default=0.1, help="simulated seconds of settling")
    ap.add_argument("--one", nargs=2, help=argparse.SUPPRESS)  # internal: size and precision, in this process
    args = ap.parse_args(argv)
    if args.one:
        print(json.dumps(one_run(int(args.one[0]), args.one[1], args.settle_s)))
        return
    rows = []
    for n in (int(x) for x in args.sizes.split(",")):
        for precision in args.precisions.split(","):
            out = subprocess.run([sys.executable, __file__, "--one", str(n), precision, "--settle-s", str(args.settle_s)],
                                 capture_output=True, text=True, check=True).stdout
            row = json.loads(out.strip().splitlines()[-1])
            last = row["readings"][-1]
            print(f"{row['elements']:8d} elements ({row['height_m']:.1f} m tall) {precision}: after {last['step']} steps "
                  f"fastest {last['max_m_s']:.2g} m/s, median {last['median_m_s']:.2g}, 90th percentile {last['p90_m_s']:.2g}",
                  flush=True)
            rows.append(row)
    save_results("settle_noise", stamped(settle_s=args.settle_s, rows=rows))


if __name__ == "__main__":
    main()
