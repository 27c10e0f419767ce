"""Why the painted shape did not survive, and what the shape grouping changes: per run, which of the
shape's bonds break, when (during a hit or later), by which criterion, on the outline or inside;
what became of the shape (stands, knocked off or toppled, shattered); and how it sways.

    python bench/fracture_diagnosis.py [--seeds 1 2 3] [--jobs 2]

Writes bench/results/fracture_diagnosis.json, docs/img/diagnosis_breaks.png (the shape's breaks over
time) and docs/img/diagnosis_sway.png (the figure's sway with and without local damping). The
numbers and plots are quoted in docs/fracture.md.
"""
from __future__ import annotations

import argparse
import os
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from bench.results_io import figure, machine, save_figure, save_results  # noqa: E402

SCENE = ROOT / "scenes" / "silhouette.toml"
IMG = ROOT / "docs" / "img"
HIT_WINDOW_S = 0.1   # a break within this long after a ball's launch counts as "during a hit"
CONFIGS = {
    "literal grouping, old material": ["fracture.grouping=literal", "material.bond_break_strain=0.02",
                                       "material.bond_break_bend_rad=0.06", "material.bond_break_twist_rad=0.08",
                                       "material.local_damping=0.0"],
    "literal grouping": ["fracture.grouping=literal"],
    "shape grouping, no local damping": ["material.local_damping=0.0"],
    "shape grouping": [],
}
CRITERIA = ("stretch", "bend", "twist")


def fate(kept_hard: float, largest_piece: float) -> str:
    if largest_piece < 0.5:
        return "shattered"
    if kept_hard < 0.5:
        return "knocked off or toppled"
    return "stands" if kept_hard >= 0.9 else "stands, partly displaced"


def run_one(job):
    label, overrides, seed = job
    from sim import Simulation, load_scene
    scene = load_scene(SCENE, overrides + [f"sim.seed={seed}", "debris.enabled=false"])
    sim = Simulation.from_scene(scene, arch="cpu")
    g, md = sim.grouping, sim.model
    hard = g.hard_elements
    upper = hard & (sim.initial_pos[:, 1] > 0.5)
    sway_t, sway_z = [], []
    for _ in range(scene.sim.frames):
        sim.step_frame()
        pos = sim.state.elem_pos.to_numpy()
        sway_t.append(sim.time_s)
        sway_z.append(float((pos[upper, 2] - sim.initial_pos[upper, 2]).mean()))
    snap = sim.snapshot()
    pairs = md.bond_pairs
    ends = hard[pairs]
    inside, outline = ends.all(axis=1), ends[:, 0] != ends[:, 1]
    broken = ~snap["bond_intact"]
    t_break = snap["bond_broken_time"]
    shots = np.array([s.time_s for s in scene.shots])
    during = np.array([((t >= shots) & (t < shots + HIT_WINDOW_S)).any() for t in t_break])
    hb = broken & inside
    s = sim.summary(snap)
    kept = np.linalg.norm(snap["elem_pos"] - sim.initial_pos, axis=1) < 2 * md.elem_radius
    return {
        "config": label, "seed": seed, "shape_iou": s["shape_iou"],
        "shape_bonds": int(inside.sum()), "shape_bonds_broken": int(hb.sum()),
        "shape_bonds_broken_by": {c: int((hb & (snap["bond_broken_by"] == k)).sum()) for k, c in enumerate(CRITERIA, 1)},
        "shape_bonds_broken_during_hits": int((hb & during).sum()),
        "outline_bonds": int(outline.sum()), "outline_broken_fraction": float(broken[outline].mean()),
        "outline_levels_median": float(np.median(g.levels[outline])), "top_level": g.top_level,
        "outline_at_top_level": float((g.levels[outline] == g.top_level).mean()),
        "kept_hard": float(kept[hard].mean()), "kept_brittle": int((kept & ~hard).sum()),
        "hard_in_one_piece": s["hard_largest_piece_fraction"],
        "fate": fate(float(kept[hard].mean()), s["hard_largest_piece_fraction"]),
        "shape_break_times_s": t_break[hb].tolist(), "shot_times_s": shots.tolist(),
        "sway_t_s": sway_t, "sway_dz_m": sway_z,
    }


def plots(rows):
    fig, axes = figure(len(CONFIGS), 1, figsize=(7, 1.6 * len(CONFIGS)), sharex=True)
    for ax, cfg in zip(axes, CONFIGS):
        rs = [r for r in rows if r["config"] == cfg]
        times = np.concatenate([r["shape_break_times_s"] for r in rs]) if rs else np.zeros(0)
        ax.hist(times, bins=np.arange(0, 1.66, 0.025), color="firebrick")
        for t in rs[0]["shot_times_s"]:
            ax.axvline(t, color="grey", lw=0.8, ls="--")
        ax.set_title(f"{cfg}: {len(times)} shape bonds broken over {len(rs)} seeds", fontsize=8)
        ax.set_ylabel("breaks", fontsize=8)
    axes[-1].set_xlabel("time (s); dashed: ball launches")
    save_figure(fig, IMG / "diagnosis_breaks.png")
    fig, ax = figure(figsize=(7, 2.8))
    for cfg, colour in (("shape grouping, no local damping", "firebrick"), ("shape grouping", "navy")):
        for r in [r for r in rows if r["config"] == cfg]:
            ax.plot(r["sway_t_s"], 100 * np.array(r["sway_dz_m"]), color=colour, lw=0.8,
                    label=f"{cfg}" if r["seed"] == rows[0]["seed"] else None)
    ax.axhspan(-3.4, 3.4, color="grey", alpha=0.15, label="within 2r (kept)")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("mean z shift of the\nfigure above 0.5 m (cm)")
    ax.legend(fontsize=7, loc="lower left")
    save_figure(fig, IMG / "diagnosis_sway.png")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args()
    os.environ["SHATTERBOX_CPU_THREADS"] = "1" if args.jobs > 1 else ""
    jobs = [(cfg, ov, seed) for cfg, ov in CONFIGS.items() for seed in args.seeds]
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        rows = list(pool.map(run_one, jobs))
    for r in rows:
        print(f"{r['config']:34s} seed {r['seed']}: IoU {r['shape_iou']:.2f}, {r['fate']}, shape bonds broken "
              f"{r['shape_bonds_broken']} ({r['shape_bonds_broken_during_hits']} during hits, {r['shape_bonds_broken_by']}), "
              f"outline broken {r['outline_broken_fraction']:.2f} (median level {r['outline_levels_median']:.0f} of "
              f"{r['top_level']}), kept brittle {r['kept_brittle']}", flush=True)
    save_results("fracture_diagnosis", {"machine": machine(), "seeds": args.seeds, "runs": rows})
    plots(rows)


if __name__ == "__main__":
    main()
