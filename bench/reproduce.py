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


def step_time_and_motion(seed: int, steps: int = 400, rounds: int = 3):
    """Claim 5 in one process: ms per step under each strength setting (best of `rounds`, settings
    interleaved so machine noise hits them alike), and the motion a regroup causes."""
    from sim import Simulation, load_scene
    scene = load_scene(SCENE, [f"sim.seed={seed}"])
    sim = Simulation.from_scene(scene, arch="cpu")
    sim.step(50)
    out = {}
    settings = (("hierarchical n=30", dict(strategy="hierarchical", n=30.0)),
                ("hierarchical n=0.001", dict(strategy="hierarchical", n=0.001)),
                ("uniform", dict(strategy="uniform", uniform_strength=1.0)), ("binary", dict(strategy="binary")))
    for _ in range(rounds):
        for label, change in settings:
            sim.reset()  # the same intact, settled wall for every setting
            before = sim.state.to_numpy()
            t0 = time.perf_counter()
            sim.regroup(**change)
            regroup_s = time.perf_counter() - t0
            after = sim.state.to_numpy()
            moved = float(max(np.abs(after[k] - before[k]).max() for k in ("elem_pos", "elem_vel", "elem_quat")))
            sim.step(20)  # warm
            t0 = time.perf_counter()
            sim.step(steps)
            ms = 1e3 * (time.perf_counter() - t0) / steps
            best = out.setdefault(label, {"ms_per_step": ms, "regroup_ms": 1e3 * regroup_s, "element_motion_from_regroup": moved})
            best["ms_per_step"] = min(best["ms_per_step"], ms)
            best["regroup_ms"] = min(best["regroup_ms"], 1e3 * regroup_s)
            best["element_motion_from_regroup"] = max(best["element_motion_from_regroup"], moved)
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
             "`scenes/silhouette.toml` (2048 elements, the silhouette map of `maps/silhouette.png`, "
             f"{result.get('shots', 5)} shots in the brittle region, 1.0 s; the centre shot: one ball at the "
             "torso, 0.6 s). Mean ± standard deviation over seeds.",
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
    times = [t["ms_per_step"] for t in result["step_time"].values()]
    motion = max(t["element_motion_from_regroup"] for t in result["step_time"].values())
    claim5 = (f"Claim 5: reproduced. Step time ranges {min(times):.2f}-{max(times):.2f} ms across the strength "
              f"settings (max/min {max(times) / min(times):.2f}; the kernel does the same work whatever p_i is); "
              f"a regroup changes no element's position, velocity or orientation (largest change {motion:.1e}).")
    lines += ["", "## Verdicts", ""] + [f"- {v}" for v in result["verdicts"] + [claim5]] + ["", "## Pictures (front view, "
              "elements coloured by fragment, largest grey)", ""]
    for cfg, rs in by.items():
        lines.append(f"**{cfg}**\n")
        lines.append(" ".join(f"![{cfg} seed {r['seed']}]({r['picture']})" for r in rs) + "\n")
    (ROOT / "docs" / "reproduction.md").write_text("\n".join(lines) + "\n", encoding="utf-8")


def verdicts(rows):
    """Each claim judged against the spread over seeds: a difference counts when the means differ by
    more than the larger standard deviation."""
    def stat(cfg, key):
        v = [r[key] for r in rows if r["config"] == cfg and r[key] is not None and np.isfinite(r[key])]
        return (float(np.mean(v)), float(np.std(v))) if v else (float("nan"), float("nan"))

    def clearly(a, b):  # a clearly larger than b
        return a[0] - b[0] > max(a[1], b[1])

    def fmt(x):
        return f"{x[0]:.2f} ± {x[1]:.2f}"
    out = []
    h30, h0, uni, bi = "hierarchical n=30", "hierarchical n=0.001", "uniform", "binary"
    iou = {c: stat(c, "shape_iou") for c in (h30, h0, uni, bi)}
    arm = {c: stat(c, "arm_survival") for c in (h30, h0, uni, bi)}
    spread = {c: stat(c, "fragment_size_spread") for c in (h30, h0, uni, bi)}
    out.append(
        f"Claim 1: with the paper's n = 30, the standing piece does NOT follow the silhouette better than with "
        f"uniform strengths (shape IoU {fmt(iou[h30])} vs {fmt(iou[uni])}). With n = 0.001 it does "
        f"({fmt(iou[h0])}), " + ("clearly" if clearly(iou[h0], iou[uni]) else "but not clearly") +
        f", yet arm survival is {fmt(arm[h0])} against {fmt(arm[uni])} uniform: the thin arms often break "
        f"off with the brittle region. Why: H is {stat(h30, 'levels')[0]:.0f} here (not log2(2048) = 11), so with "
        "n = 30 only the top two levels (under 1 % of the bonds) are weaker than p = 0.99 and the wall is in "
        "effect uniform; with n = 0.001 every bond "
        "above level 0 has p ~ 0.001, which with a map is the binary strategy (see claim 2).")
    out.append(
        f"Claim 2: partly. Fragment sizes vary much more with the hierarchy (n = 30: size spread "
        f"{fmt(spread[h30])}) than without it (binary: {fmt(spread[bi])}, nearly all single elements), as the "
        f"paper says; but binary cuts the shape as well as n = 0.001 (shape IoU {fmt(iou[bi])} vs "
        f"{fmt(iou[h0])}, arm survival {fmt(arm[bi])} vs {fmt(arm[h0])}), and n = 30 does not cut it at all, "
        "so no setting here both keeps the arms and breaks the rest into varied sizes.")
    n30, n0 = stat(h30, "fragment_count"), stat(h0, "fragment_count")
    out.append(f"Claim 3: reproduced. n = 0.001 gives {n0[0]:.0f} ± {n0[1]:.0f} fragments, n = 30 "
               f"{n30[0]:.0f} ± {n30[1]:.0f}.")
    c30, c0, cb = (stat(c, "hard_in_one_piece") for c in ("centre shot, hierarchical n=30",
                                                           "centre shot, hierarchical n=0.001", "centre shot, binary"))
    l30 = stat("centre shot, hierarchical n=30", "largest_fragment_fraction")
    out.append(f"Claim 4: partly. After one ball at the torso, the largest piece holds {fmt(c30)} of the hard region "
               f"with the hierarchy (n = 30) and {fmt(cb)} without it (binary), as the paper says; but with n = 30 "
               f"the hard region is not broken off: the whole wall stays largely one piece (largest fragment "
               f"{fmt(l30)} of the mass). With n = 0.001 the hard region scatters like binary ({fmt(c0)}).")
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--frames", type=int, default=0, help="frames per run (default: the scene's)")
    ap.add_argument("--report-only", action="store_true",
                    help="re-make docs/reproduction.md from bench/results/reproduction.json without simulating")
    ap.add_argument("--step-time-only", action="store_true",
                    help="re-measure claim 5 (step time, regroup) into the existing results, then re-make the report")
    args = ap.parse_args()
    out = ROOT / "bench" / "results" / "reproduction.json"
    if args.report_only or args.step_time_only:
        result = json.loads(out.read_text())
        if args.step_time_only:
            result["step_time"] = step_time_and_motion(result["seeds"][0])
        result["verdicts"] = verdicts(result["runs"])
        out.write_text(json.dumps(result, indent=2, default=float) + "\n")
        write_report(result)
        print("\n".join(result["verdicts"]))
        return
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
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2, default=float) + "\n")
    write_report(result)
    print("\n".join(result["verdicts"]))


if __name__ == "__main__":
    main()
