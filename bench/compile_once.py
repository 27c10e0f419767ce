"""Start-up and step time of the engine: what a new simulation costs once kernels exist.

Runs, in one process and in this order: the default scene (first simulation: builds, compiles,
settles), the same scene with another material (a second simulation: reuses the compiled kernels
where the engine allows it), a reset, the step time of the default wall and of a 8192-element wall on
the parallel loop with every element awake, then a two-element scene and the same with another
stiffness (what the physics tests do). Writes bench/results/compile_once.json (one entry per
--label). Start times include the first frame; with an empty Taichi cache
(TI_OFFLINE_CACHE_FILE_PATH=an empty folder) they include every compile.

    python bench/compile_once.py [--label NAME] [--steps 400]

Run it on an older checkout with PYTHONPATH pointing at that checkout to compare (the numbers
go into BENCHMARKS.md as before / after).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # this checkout's sim/, also when run from an older one


def timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--label", default="current")
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--out", default=None, help="JSON path (default bench/results/compile_once.json)")
    args = ap.parse_args(argv)
    from sim import Simulation, load_scene
    scenes = ROOT / "scenes"
    tests = ROOT / "tests" / "scenes"
    row = {"label": args.label}

    def start(path, overrides=()):
        def make():
            sim = Simulation.from_scene(load_scene(path, list(overrides)), arch="cpu")
            sim.step_frame()  # the first frame compiles whatever the constructor did not
            return sim
        return timed(make)

    def step_ms(sim):
        sim.step(20)
        _, t = timed(lambda: sim.step(args.steps))
        return 1e3 * t / args.steps

    first, row["default_first_start_s"] = start(scenes / "default.toml")
    del first
    second, row["default_second_start_s"] = start(scenes / "default.toml", ["material.bond_stiffness_n_m=1.2e5"])
    _, row["default_reset_s"] = timed(second.reset)
    del second
    # step time with every element awake (a settled wall asleep costs next to nothing): the default
    # wall (serial loop on a CPU) and a 4x bigger one on the parallel loop
    awake, _ = start(scenes / "default.toml", ["sim.sleep=false"])
    row["default_step_ms"] = step_ms(awake)
    del awake
    big, _ = start(scenes / "default.toml", ["sim.sleep=false", 'sim.step_loop="parallel"', "wall.elements=8192",
                                             "wall.size_m=[2.0, 2.0, 0.08]", "wall.settle_s=0.0"])
    row["big_parallel_step_ms"] = step_ms(big)
    del big
    a, row["tiny_first_start_s"] = start(tests / "two_bonded.toml")
    del a
    b, row["tiny_second_start_s"] = start(tests / "two_bonded.toml", ["material.bond_stiffness_n_m=2e5"])
    del b
    print(json.dumps(row, indent=1))
    out = Path(args.out) if args.out else ROOT / "bench" / "results" / "compile_once.json"
    data = json.loads(out.read_text()) if out.exists() else {}
    data[args.label] = row
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(data, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
