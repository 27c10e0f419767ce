"""The all-awake step of a scene, variants side by side in one process (a noisy host's fair A/B).

    python bench/awake_step.py [--scene scenes/silhouette.toml] [--frame 25] [--window 100]
                               [--rounds 20] [--variants threads=1 threads=2 ...] [--out NAME]

Each variant is a Simulation of the same scene (the same wall: packing and bonds are seeded) with
its own settings, stepped to `--frame` (by default frame 25 of the silhouette scene, where the
first shot has woken all 2048 elements and a third of the bonds are broken), then the variants
take turns: each round every variant steps one window of `--window` steps and is timed. The
variants' states drift apart (f32 rounding, a different bond loop), so they are statistically,
not bit-for-bit, the same load; the states move on through the break-up as the rounds go.
Alternating windows share the host's slow and fast spells, so the per-round ratio against the
first variant is steadier than separate runs (whose stepping times varied by 30 % on a host
with 8 % steal). Writes the median us per step of each variant and the median of the per-round
ratios to bench/results/<out>.json.

A variant is `key=value[,key=value]` of:
- threads=N: sim.frame_loop_threads (1: one core; 0: all Taichi's CPU threads)
- lanes=0|1: SHATTERBOX_BOND_LANES (the bond loop 8 bonds at a time, sim/step/bond_lanes.py)
- breaking=0: no bond or anchor breaks from the first timed window on (Control.breaking_enabled,
  as while settling): what the breaking tests cost (the states then drift further apart)
- any scene key given as section.key=value (as `--set` takes it), e.g. material.rotational_inertia_scale=1.4
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.results_io import save_results, stamped  # noqa: E402


def parse_variant(text: str) -> tuple[dict, list, dict]:
    """(environment, scene overrides, run-time controls) of one variant."""
    env, overrides, controls = {}, [], {}
    for item in filter(None, text.split(",")):
        key, _, value = item.partition("=")
        if key == "threads":
            overrides.append(f"sim.frame_loop_threads={int(value)}")
        elif key == "lanes":
            env["SHATTERBOX_BOND_LANES"] = value
        elif key == "breaking":
            controls["breaking_enabled"] = int(value)
        elif "." in key:
            overrides.append(item)
        else:
            raise SystemExit(f"awake_step: variant {text!r}: unknown key {key!r} "
                             "(threads, lanes, breaking or section.key)")
    return env, overrides, controls


def make_variant(scene_path: str, text: str, frame: int):
    from sim import Simulation, load_scene
    env, overrides, controls = parse_variant(text)
    saved = {k: os.environ.get(k) for k in env}
    os.environ.update(env)  # read when the simulation's structure is fixed (its kernels)
    try:
        sim = Simulation.from_scene(load_scene(scene_path, overrides), arch="cpu")
    finally:
        for k, v in saved.items():
            os.environ.pop(k, None) if v is None else os.environ.__setitem__(k, v)
    for _ in range(frame):
        sim.step_frame()
    for name, value in controls.items():
        getattr(sim.control, name)[None] = value
    return sim


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scene", default="scenes/silhouette.toml")
    ap.add_argument("--frame", type=int, default=25, help="frames stepped before the timing starts")
    ap.add_argument("--window", type=int, default=100, help="steps per timed window")
    ap.add_argument("--rounds", type=int, default=20)
    ap.add_argument("--variants", nargs="+", default=["threads=1", "threads=0"])
    ap.add_argument("--out", default="awake_step")
    args = ap.parse_args(argv)
    if len(set(args.variants)) != len(args.variants):
        raise SystemExit("awake_step: each variant once")
    scene = str(ROOT / args.scene)  # an absolute --scene stays as it is
    sims = {v: make_variant(scene, v, args.frame) for v in args.variants}
    for sim in sims.values():  # compile every variant's kernels for the window's step count before timing
        sim.step(args.window)
    times = {v: [] for v in args.variants}
    awake = {v: [] for v in args.variants}
    for r in range(args.rounds):
        order = args.variants if r % 2 == 0 else args.variants[::-1]  # neither always goes first
        for v in order:
            sim = sims[v]
            t0 = time.perf_counter()
            sim.step(args.window)  # ends with the host's one wait for the device
            times[v].append((time.perf_counter() - t0) / args.window)
            awake[v].append(int(sim.state.elem_awake.to_numpy().sum()))
    base = times[args.variants[0]]
    rows = []
    for v in args.variants:
        sim = sims[v]
        ratios = [b / t for b, t in zip(base, times[v])]
        rows.append({"variant": v, "us_per_step_median": 1e6 * statistics.median(times[v]),
                     "us_per_step_min": 1e6 * min(times[v]), "speedup_vs_first_median": statistics.median(ratios),
                     "speedup_vs_first_per_round": ratios, "awake_median": statistics.median(awake[v]),
                     "us_per_step": [1e6 * t for t in times[v]], "frame_loop_threads": sim.solver.threads})
        print(f"{v:40s} {rows[-1]['us_per_step_median']:8.1f} us/step (min {rows[-1]['us_per_step_min']:.1f}), "
              f"x{rows[-1]['speedup_vs_first_median']:.3f} vs {args.variants[0]} (median of {args.rounds} rounds), "
              f"awake {rows[-1]['awake_median']:.0f}")
    path = save_results(args.out, stamped(scene=args.scene, frame=args.frame, window=args.window, rounds=args.rounds,
                                          dt_s=sims[args.variants[0]].dt, rows=rows))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
