"""Big walls: how long a wall of N elements takes to be packed, bonded, put in equilibrium under
gravity and made ready to step, phase by phase, and its peak memory. Writes
bench/results/big_wall.json and docs/img/big_wall.png.

    python bench/big_wall.py [--sizes 10000,100000] [--height-m 2] [--settle-s 0.05] [--timeout-s 3600]

Walls keep the paper's element radius (0.017 m), depth (0.08 m) and packing density, 2 m tall
(twice the paper's wall, under the ~2.7 m at which a wall of this material buckles under its own
weight) and as wide as the count needs (10^5 elements: 24.4 m, 10^6: 244 m); `--height-m 0` makes
them square as before (10^5: 7.0 x 7.0 m, 10^6: 22.1 x 22.1 m: walls that lean over by
themselves, whose settle never ends); gravity on, the scene's
default settle, no Voronoi cells (a run needs none; `record` builds them). Each size runs in a
process of its own, so its peak resident memory is its own.
"""
from __future__ import annotations

import argparse
import json
import math
import resource
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.results_io import RESULTS, figure, machine, save_figure, save_results  # noqa: E402

# Walls 2 m tall by default: a square wall of 10^5 elements (7 m) or 10^6 (22 m) at the paper's depth
# is far past its self-weight buckling height (~2.7 m for the default material,
# sim.step.equilibrium.self_weight_buckling_height) and leans over by itself, so its settle never
# ends (BENCHMARKS.md, Big walls)
HEIGHT_M = 2.0
PHASES = ("packing", "bonds", "stability", "setup", "equilibrium", "settle")


def wall_size(elements: int, height_m: float) -> tuple:
    """(width, height, depth) of a wall of the paper's density (2048 elements per 1 m x 1 m) and
    depth: `height_m` tall (0: square)."""
    area = elements / 2048.0
    height = height_m if height_m > 0 else math.sqrt(area)
    return (area / height, height, 0.08)


def one_size(elements: int, settle_s: float, height_m: float = HEIGHT_M) -> dict:
    """Build one wall in this process; its phases, totals and peak memory."""
    from sim import Scene, WallSpec
    from sim.simulation import Simulation
    size = wall_size(elements, height_m)
    scene = Scene(wall=WallSpec(size_m=size, elements=elements, settle_s=settle_s))
    t0 = time.perf_counter()
    sim = Simulation.from_scene(scene, arch="cpu")
    ready_s = time.perf_counter() - t0
    t1 = time.perf_counter()
    sim.step_frame()
    return {"elements": sim.model.n_elements, "bonds": sim.model.n_bonds, "ready_s": ready_s,
            "phases_s": sim.build_phases_s, "first_frame_s": time.perf_counter() - t1,
            "steps_per_frame": sim.scene.steps_per_frame, "dt_s": sim.dt, "settle_steps": sim.settle_steps, "step_loop": sim.summary()["step_loop"],
            "peak_rss_gib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2 ** 20,
            "size_m": list(size), "buckling_height_m": sim.model.info.get("buckling_height_m"),
            "warnings": sim.warnings}


def plot(rows, path):
    fig, ax = figure(figsize=(7, 4))
    left = [0.0] * len(rows)
    labels = [f"{r['elements']:,}" for r in rows]
    for phase in PHASES:
        widths = [r["phases_s"].get(phase, 0.0) for r in rows]
        ax.barh(labels, widths, left=left, label=phase)
        left = [a + b for a, b in zip(left, widths)]
    ax.set_xlabel("seconds to ready to step (gravity on, equilibrium, settled)")
    ax.set_ylabel("elements")
    ax.legend(fontsize=8)
    save_figure(fig, path)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", default="10000,100000", help="comma-separated element counts")
    ap.add_argument("--settle-s", type=float, default=0.05, help="wall.settle_s of every wall (the default 0.05)")
    ap.add_argument("--height-m", type=float, default=HEIGHT_M,
                    help=f"wall height (default {HEIGHT_M:g}: it can stand; 0: square, as wide as tall)")
    ap.add_argument("--timeout-s", type=float, default=3600.0, help="give a size up after this long")
    ap.add_argument("--one", type=int, help=argparse.SUPPRESS)  # internal: build this size here
    args = ap.parse_args(argv)
    if args.one:
        print(json.dumps(one_size(args.one, args.settle_s, args.height_m)))
        return 0
    rows = []
    for n in [int(s) for s in args.sizes.split(",")]:
        cmd = [sys.executable, __file__, "--one", str(n), "--settle-s", str(args.settle_s), "--height-m", str(args.height_m)]
        try:
            proc = subprocess.run(cmd, capture_output=True, text=True, timeout=args.timeout_s, cwd=ROOT)
        except subprocess.TimeoutExpired:
            rows.append({"elements": n, "error": f"over {args.timeout_s:.0f} s"})
            print(f"{n:>9,} elements: over {args.timeout_s:.0f} s", flush=True)
            continue
        if proc.returncode != 0:
            rows.append({"elements": n, "error": proc.stderr.strip().splitlines()[-1:]})
            print(f"{n:>9,} elements: failed: {proc.stderr.strip()[-400:]}", flush=True)
            continue
        row = json.loads(proc.stdout.strip().splitlines()[-1])
        rows.append(row)
        parts = ", ".join(f"{k} {v:.1f}" for k, v in row["phases_s"].items())
        print(f"{row['elements']:>9,} elements, {row['bonds']:,} bonds: ready in {row['ready_s']:.1f} s ({parts}); "
              f"peak {row['peak_rss_gib']:.2f} GiB; first frame {row['first_frame_s']:.1f} s", flush=True)
    # sizes run earlier (a 10^6 wall takes half an hour here) stay unless re-run now
    previous = RESULTS / "big_wall.json"
    if previous.exists():
        kept = [r for r in json.loads(previous.read_text()).get("rows", [])
                if r["elements"] not in {row["elements"] for row in rows} and "error" not in r]
        rows = sorted(kept + rows, key=lambda r: r["elements"])
    ok = [r for r in rows if "error" not in r]
    save_results("big_wall", {"machine": machine(), "settle_s": args.settle_s, "rows": rows})
    if ok:
        plot(ok, ROOT / "docs" / "img" / "big_wall.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
