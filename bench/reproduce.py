"""Reproduce the paper's claims (METHOD.md section 7) with numbers and pictures; writes
bench/results/reproduction.json, docs/img/repro_*.png and docs/reproduction.md.

    python bench/reproduce.py [--seeds 1 2 3] [--jobs 2] [--frames N]

Every configuration runs on the silhouette scene (scenes/silhouette.toml) for several packing
seeds; runs go two at a time, one CPU thread each. Claims:
 1. hierarchical grouping leaves the silhouette standing, arms included; uniform strengths cut the arms
 2. without the hierarchy (binary) the arms are cut too and fragments are nearly one size
 3. n = 0.001 gives many more small fragments than n = 30
 4. a ball at the centre of the hard region breaks it off largely as one piece with the hierarchy,
    scattered without it
 5. step time does not depend on the strengths; regrouping moves no element
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
SCENE = ROOT / "scenes" / "silhouette.toml"
IMG = ROOT / "docs" / "img"

CONFIGS = {
    "hierarchical n=30": ["fracture.n=30.0"],
    "hierarchical n=0.001": ["fracture.n=0.001"],
    "uniform": ["fracture.strategy=uniform", "fracture.n=30.0", "fracture.uniform_strength=0.0"],
    "binary": ["fracture.strategy=binary", "fracture.binary_brittle_strength=0.001"],
}
CENTRE_CONFIGS = {"centre shot, hierarchical n=30": ["fracture.n=30.0"],
                  "centre shot, hierarchical n=0.001": ["fracture.n=0.001"],
                  "centre shot, binary": ["fracture.strategy=binary", "fracture.binary_brittle_strength=0.001"]}


def arm_elements(model, hard_elements):
    """The silhouette's raised arms: hard elements beside the head and above the shoulders."""
    x, y = model.elem_pos0[:, 0], model.elem_pos0[:, 1]
    return hard_elements & (np.abs(x) > 0.17) & (y > 0.5)


def run_one(job):
    label, overrides, seed, frames, centre = job
    from app.pictures import state_picture
    from sim import Shot, Simulation, load_scene
    scene = load_scene(SCENE, overrides + [f"sim.seed={seed}"])
    if centre:
        scene.shots = [Shot(time_s=0.05, position_m=(0.0, 0.45, 0.3), velocity_m_s=(0.0, 0.0, -15.0), radius_m=0.08)]
    sim = Simulation.from_scene(scene, arch="cpu")
    for _ in range(frames or scene.sim.frames):
        sim.step_frame()
    snap = sim.snapshot()
    s = sim.summary(snap)
    g, md = sim.grouping, sim.model
    frag = snap["fragment_id"]
    standing = s["shape_iou"] is not None
    from sim.metrics import standing_fragments
    stand_ids = standing_fragments(frag, snap["elem_pos"], sim.initial_pos, 2 * md.elem_radius)
    largest_standing = stand_ids[np.argmax([(frag == f).sum() for f in stand_ids])] if len(stand_ids) else -1
    arms = arm_elements(md, g.hard_elements)
    hard = g.hard_elements
    hard_ids, hard_counts = np.unique(frag[hard], return_counts=True)
    name = f"repro_{label.replace(' ', '_').replace(',', '').replace('=', '')}_seed{seed}.png"
    IMG.mkdir(parents=True, exist_ok=True)
    state_picture(snap, md.elem_radius, title=f"{label}, seed {seed}, t = {sim.time_s:.2f} s").save(IMG / name)
    return {
        "config": label, "seed": seed, "picture": f"img/{name}",
        "shape_iou": s["shape_iou"] if standing else None,
        "arm_survival": float((frag[arms] == largest_standing).mean()) if arms.any() else None,
        "hard_in_one_piece": float(hard_counts.max() / hard.sum()),
        "fragment_count": s["fragment_count"], "largest_fragment_fraction": s["largest_fragment_fraction"],
        "fragment_size_spread": s["fragment_size_spread"], "fragments_of_one_element": s["fragments_of_one_element"],
        "rosin_rammler_k": s["rosin_rammler_k"], "rosin_rammler_d63_m": s["rosin_rammler_d63_m"],
        "bonds_broken": s["bonds_broken"], "levels": s["levels"], "sim_time_s": s["sim_time_s"],
        "wall_time_s": s["wall_time_s"], "ms_per_step": 1e3 * s["wall_time_s"] / max(s["steps"], 1),
    }


def step_time_and_motion(seed: int, steps: int = 300):
    """Claim 5 in one process: ms per step under each strength setting, and motion caused by regroups."""
    from sim import Simulation, load_scene
    scene = load_scene(SCENE, [f"sim.seed={seed}"])
    sim = Simulation.from_scene(scene, arch="cpu")
    sim.step(50)
    out = {}
    for label, change in (("hierarchical n=30", dict(strategy="hierarchical", n=30.0)),
                          ("hierarchical n=0.001", dict(n=0.001)), ("uniform", dict(strategy="uniform", uniform_strength=1.0)),
                          ("binary", dict(strategy="binary"))):
        before = sim.state.to_numpy()
        t0 = time.perf_counter()
        sim.regroup(**change)
        regroup_s = time.perf_counter() - t0
        after = sim.state.to_numpy()
        moved = float(max(np.abs(after[k] - before[k]).max() for k in ("elem_pos", "elem_vel", "elem_quat")))
        sim.step(20)  # warm
        t0 = time.perf_counter()
        sim.step(steps)
        out[label] = {"ms_per_step": 1e3 * (time.perf_counter() - t0) / steps, "regroup_ms": 1e3 * regroup_s,
                      "element_motion_from_regroup": moved}
    return out


def summarise(rows, key):
    vals = [r[key] for r in rows if r[key] is not None and np.isfinite(r[key])]
    if not vals:
        return "n/a"
    return f"{np.mean(vals):.3g} ± {np.std(vals):.2g}" if len(vals) > 1 else f"{vals[0]:.3g}"


def write_report(result):
    rows = result["runs"]
    by = {}
    for r in rows:
        by.setdefault(r["config"], []).append(r)
    lines = ["# Reproducing the paper's claims", "",
             "Generated by `python bench/reproduce.py` (do not edit by hand). Machine: "
             f"{result['machine']}; Taichi arch cpu, f32; seeds {result['seeds']}; scene "
             "`scenes/silhouette.toml` (2048 elements, the silhouette map of `maps/silhouette.png`, six "
             f"shots in the brittle region; {result['frames']} frames). Mean ± standard deviation over seeds.",
             "", "Definitions: `shape_iou` is the intersection over union of the hard region's elements with the "
             "largest fragment still standing (median element displacement below one element diameter); "
             "`arm_survival` the fraction of the arms' elements (hard, |x| > 0.17 m, y > 0.5 m) in that "
             "fragment; `hard in one piece` the fraction of hard elements in their largest fragment; "
             "`size spread` the standard deviation of ln(fragment diameter); Rosin-Rammler k the "
             "uniformity exponent (larger: more uniform sizes).", "",
             "| configuration | shape IoU | arm survival | hard in one piece | fragments | single elements | "
             "largest fraction | size spread | Rosin-Rammler k |", "|---|---|---|---|---|---|---|---|---|"]
    for cfg, rs in by.items():
        lines.append(f"| {cfg} | {summarise(rs, 'shape_iou')} | {summarise(rs, 'arm_survival')} | "
                     f"{summarise(rs, 'hard_in_one_piece')} | {summarise(rs, 'fragment_count')} | "
                     f"{summarise(rs, 'fragments_of_one_element')} | {summarise(rs, 'largest_fragment_fraction')} | "
                     f"{summarise(rs, 'fragment_size_spread')} | {summarise(rs, 'rosin_rammler_k')} |")
    lines += ["", "## Step time and regrouping (claim 5)", "",
              "| strengths | ms per step | regroup ms | largest change of any element's position, velocity or orientation by the regroup |",
              "|---|---|---|---|"]
    for label, t in result["step_time"].items():
        lines.append(f"| {label} | {t['ms_per_step']:.3f} | {t['regroup_ms']:.2f} | {t['element_motion_from_regroup']:.1e} |")
    lines += ["", "## Verdicts", ""] + [f"- {v}" for v in result["verdicts"]] + ["", "## Pictures (front view, "
              "elements coloured by fragment, largest grey)", ""]
    for cfg, rs in by.items():
        lines.append(f"**{cfg}**\n")
        lines.append(" ".join(f"![{cfg} seed {r['seed']}]({r['picture']})" for r in rs) + "\n")
    (ROOT / "docs" / "reproduction.md").write_text("\n".join(lines) + "\n", encoding="utf-8")


def verdicts(rows):
    def mean(cfg, key):
        v = [r[key] for r in rows if r["config"] == cfg and r[key] is not None]
        return float(np.mean(v)) if v else float("nan")
    out = []
    best = max(("hierarchical n=30", "hierarchical n=0.001"), key=lambda c: mean(c, "shape_iou"))
    h, u, b = (mean(c, "arm_survival") for c in (best, "uniform", "binary"))
    hi, ui, bi = (mean(c, "shape_iou") for c in (best, "uniform", "binary"))
    out.append(f"Claim 1 ({'reproduced' if hi > ui and h > u else 'NOT reproduced'}): shape IoU {best} "
               f"{hi:.2f} vs uniform {ui:.2f}; arm survival {h:.2f} vs {u:.2f}.")
    hs, bs = mean(best, "fragment_size_spread"), mean("binary", "fragment_size_spread")
    out.append(f"Claim 2 ({'reproduced' if h > b and hs > bs else 'NOT reproduced'}): arm survival {best} "
               f"{h:.2f} vs binary {b:.2f}; fragment size spread {hs:.2f} vs {bs:.2f}; shape IoU binary {bi:.2f}.")
    n30, n0 = mean("hierarchical n=30", "fragment_count"), mean("hierarchical n=0.001", "fragment_count")
    out.append(f"Claim 3 ({'reproduced' if n0 > n30 else 'NOT reproduced'}): fragments with n = 0.001: {n0:.0f}, "
               f"with n = 30: {n30:.0f}.")
    ch = mean("centre shot, hierarchical n=30", "hard_in_one_piece")
    cb = mean("centre shot, binary", "hard_in_one_piece")
    out.append(f"Claim 4 ({'reproduced' if ch > cb else 'NOT reproduced'}): after a shot at the torso, the largest "
               f"piece holds {ch:.2f} of the hard region with the hierarchy (n = 30) and {cb:.2f} without it (binary).")
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--frames", type=int, default=0, help="frames per run (default: the scene's)")
    args = ap.parse_args()
    os.environ["SHATTERBOX_CPU_THREADS"] = "1" if args.jobs > 1 else ""
    jobs = [(label, ov, seed, args.frames, False) for label, ov in CONFIGS.items() for seed in args.seeds]
    jobs += [(label, ov, seed, args.frames or 36, True) for label, ov in CENTRE_CONFIGS.items()
             for seed in args.seeds[:2]]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        rows = []
        for row in pool.map(run_one, jobs):
            rows.append(row)
            print(f"[{time.perf_counter() - t0:6.0f} s] {row['config']:28s} seed {row['seed']}: iou {row['shape_iou']}, "
                  f"arms {row['arm_survival']}, fragments {row['fragment_count']}", flush=True)
    os.environ["SHATTERBOX_CPU_THREADS"] = ""
    with ProcessPoolExecutor(max_workers=1) as pool:  # timing alone on the machine, all threads
        step_time = pool.submit(step_time_and_motion, args.seeds[0]).result()
    result = {"machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
              "seeds": args.seeds, "frames": args.frames or "scene default", "runs": rows,
              "step_time": step_time, "verdicts": verdicts(rows)}
    out = ROOT / "bench" / "results" / "reproduction.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2, default=float) + "\n")
    write_report(result)
    print("\n".join(result["verdicts"]))


if __name__ == "__main__":
    main()
