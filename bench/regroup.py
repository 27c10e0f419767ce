"""Regroup time: a new map (or p0/pH/n) applied to a running simulation, for the paper's wall and a
wall of about one million bonds. Writes bench/results/regroup.json.

    python bench/regroup.py [--big-elements 170000]
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.results_io import stamped  # noqa: E402
from sim import Scene, Simulation, WallSpec  # noqa: E402
from sim.scene.brittleness import load_map  # noqa: E402


def time_regroups(sim, maps, repeats=5):
    """Median seconds of: a map change (levels + strengths), and a p0/pH/n change (strengths only)."""
    pos = sim.state.elem_pos.to_numpy()
    map_times, param_times = [], []
    for r in range(repeats):
        bmap = maps[r % len(maps)]
        sim.fracture.forget()
        t0 = time.perf_counter()
        sim.regroup(bmap, strategy="hierarchical")
        map_times.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        sim.regroup(n=30.0 if r % 2 else 0.001)
        param_times.append(time.perf_counter() - t0)
    moved = float(np.abs(sim.state.elem_pos.to_numpy() - pos).max())
    return float(np.median(map_times)), float(np.median(param_times)), moved


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--big-elements", type=int, default=170_000, help="elements of the big wall (~6 bonds each)")
    ap.add_argument("--out", default=str(ROOT / "bench" / "results" / "regroup.json"))
    args = ap.parse_args()
    maps = [load_map(ROOT / "maps" / f"{n}.png") for n in ("silhouette", "upper_half_brittle", "star")]
    rows = []
    # settle_s = 0: the regroup cost does not depend on the start state, and the big wall skips a 1M-DOF solve
    for label, wall in (("paper wall", WallSpec(settle_s=0.0)),
                        ("big wall", WallSpec(size_m=(6.0, 3.0, 0.36), elements=args.big_elements, element_radius_m=0.017, settle_s=0.0))):
        t0 = time.perf_counter()
        sim = Simulation.from_scene(Scene(wall=wall), arch="cpu")
        build = time.perf_counter() - t0
        sim.step(2)
        t_map, t_param, moved = time_regroups(sim, maps)
        rows.append({"wall": label, "elements": sim.model.n_elements, "bonds": sim.model.n_bonds,
                     "levels_H": sim.grouping.top_level, "regroup_map_s": t_map, "regroup_params_s": t_param,
                     "max_element_motion_m": moved, "build_s": build})
        print(rows[-1], flush=True)
    result = stamped(arch="cpu", rows=rows)
    Path(args.out).write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
