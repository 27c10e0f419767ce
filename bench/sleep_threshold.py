"""What a higher sleep threshold buys and costs: the painted-shape scenes at two sleep speeds.

    python bench/sleep_threshold.py [--speeds 0.005 0.02] [--seeds 1 2] [--jobs 2]

Runs `shatterbox run scenes/<name>.toml` for the shape scenes (silhouette, tree, cactus, arch,
lettering) at each `sim.sleep_speed_m_s` and packing seed, `--jobs` at a time with one CPU thread
each, and reports per run the stepping time and the answer: shape IoU, the standing fragment's
IoU, fraction of bonds broken, fragments, largest fragment. Writes bench/results/sleep_threshold.json.

Sleeping freezes an element that stayed below the speed for `sim.sleep_after_s`; a higher speed lets
the wall fall asleep sooner after each hit (the elastic wave keeps every element above 5 mm/s for
3-5 frames), but it also freezes pieces that are still moving slowly: a painted shape that sways,
or a piece still sliding off it.
"""
from __future__ import annotations

import argparse
import itertools
import json
import os
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.results_io import machine, save_results  # noqa: E402

SCENES = ("silhouette", "tree", "cactus", "arch", "lettering")


def run(scene: str, seed: int, speed: float, out: Path) -> dict:
    env = dict(os.environ, SHATTERBOX_CPU_THREADS="1", PYTHONPATH=str(ROOT))
    subprocess.run([sys.executable, "-m", "app.cli", "run", f"scenes/{scene}.toml", "--quiet", "--set", f"sim.seed={seed}",
                    "--set", f"sim.sleep_speed_m_s={speed}", "--summary", str(out)], cwd=ROOT, env=env, check=True,
                   capture_output=True)
    s = json.loads(out.read_text())
    masses = s["fragment_masses_kg"]
    return {"scene": scene, "seed": seed, "sleep_speed_m_s": speed, "stepping_s": s["wall_time_s"],
            "shape_iou": s.get("shape_iou"), "standing_fragment_iou": s.get("standing_fragment_iou"),
            "bonds_broken_fraction": s["bonds_broken"] / s["bonds"], "fragments": len(s["fragments"]),
            "largest_fragment_mass_fraction": masses[0] / sum(masses)}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--speeds", type=float, nargs="+", default=[0.005, 0.02], help="sim.sleep_speed_m_s values")
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args(argv)
    jobs = list(itertools.product(SCENES, args.seeds, args.speeds))
    with tempfile.TemporaryDirectory() as tmp, ThreadPoolExecutor(args.jobs) as pool:
        rows = list(pool.map(lambda j: run(*j, Path(tmp) / f"{j[0]}_{j[1]}_{j[2]}.json"), jobs))
    print("| scene | seed | sleep speed | stepping | shape IoU | standing IoU | bonds broken | fragments |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['scene']} | {r['seed']} | {100 * r['sleep_speed_m_s']:g} cm/s | {r['stepping_s']:.1f} s | "
              f"{r['shape_iou']:.3f} | {r['standing_fragment_iou']:.3f} | {r['bonds_broken_fraction']:.4f} | {r['fragments']} |")
    save_results("sleep_threshold", {"machine": machine(), "jobs": args.jobs, "rows": rows})


if __name__ == "__main__":
    main()
