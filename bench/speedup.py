"""Speed-up against an earlier commit: simulated seconds per wall-clock second, side by side.

    python bench/speedup.py [--baseline 543bdd8] [--scenes default silhouette] [--repeats 1]
                            [--out PATH.json]

Checks the baseline commit out into a temporary folder (`git archive`), then runs
`python -m app.cli run scenes/<name>.toml` of each version in turn (each version's own scene file,
as shipped), one process at a time, interleaved: before, after, before, after... "After" is this
working tree. From each run's summary: the stepping time (`wall_time_s`: no build, no settling),
the settling time, the process's whole time, and the answer (fraction of bonds broken, fragments,
largest fragment's mass fraction, shape IoU), so a speed-up that changed the answer shows. The
table gives the best run of each version against each other, and each round's ratio.
Writes bench/results/speedup.json and prints a markdown table for BENCHMARKS.md.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.results_io import machine, save_results  # noqa: E402

BASELINE = "543bdd8"  # the engine before issue 13 (its measurements are in the issue)


def checkout(commit: str, into: Path) -> Path:
    """The commit's files (no .git) in a fresh folder."""
    into.mkdir(parents=True, exist_ok=True)
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", commit], check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(into)], input=archive, check=True)
    return into


def run(version_dir: Path, scene: str, out: Path) -> dict:
    env = dict(os.environ, PYTHONPATH=str(version_dir))
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "app.cli", "run", f"scenes/{scene}.toml", "--quiet",
                           "--summary", str(out)], cwd=version_dir, env=env, capture_output=True, text=True)
    process_s = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"{version_dir} {scene}: exit {proc.returncode}\n{proc.stderr[-2000:]}")
    s = json.loads(out.read_text())
    masses = s["fragment_masses_kg"]
    return {
        "sim_s": s["sim_time_s"], "step_wall_s": s["wall_time_s"], "settle_s": s["settle_time_s"],
        "process_s": process_s, "dt_s": s["dt"], "steps": s["steps"],
        "sim_s_per_wall_s": s["sim_time_s"] / s["wall_time_s"],
        "bonds_broken_fraction": s["bonds_broken"] / s["bonds"], "fragments": len(s["fragments"]),
        "largest_fragment_mass_fraction": masses[0] / sum(masses), "shape_iou": s.get("shape_iou"),
    }


def round_speedups(before: list[dict], after: list[dict]) -> list[float]:
    """Each round's speed-up: after over before of the same round. The two runs of a round are
    minutes apart, so a slow spell of the machine tends to slow both, where the best of each
    version may pair one's quiet minute with the other's slow one."""
    return [a["sim_s_per_wall_s"] / b["sim_s_per_wall_s"] for b, a in zip(before, after)]


def table(rows: list[dict], baseline: str) -> str:
    out = [f"| scene | version | dt | stepping | settling | whole run | simulated s / wall s | x {baseline} | x per round | bonds broken | fragments | largest fragment | shape IoU |",
           "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        iou = "-" if r["shape_iou"] is None else f"{r['shape_iou']:.3f}"
        rounds = " / ".join(f"{x:.2f}" for x in r.get("round_speedups", [])) or "-"
        out.append(f"| {r['scene']} | {r['version']} | {1e6 * r['dt_s']:.1f} us | {r['step_wall_s']:.1f} s | "
                   f"{r['settle_s']:.1f} s | {r['process_s']:.1f} s | {r['sim_s_per_wall_s']:.4f} | "
                   f"{r['speedup']:.2f} | {rounds} | {r['bonds_broken_fraction']:.3f} | {r['fragments']} | "
                   f"{r['largest_fragment_mass_fraction']:.3f} | {iou} |")
    return "\n".join(out)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--baseline", default=BASELINE, help=f"commit to compare with (default {BASELINE})")
    ap.add_argument("--scenes", nargs="+", default=["default", "silhouette"], help="scenes/<name>.toml of each version")
    ap.add_argument("--repeats", type=int, default=1, help="runs of each version and scene (the best is kept)")
    ap.add_argument("--out", type=Path, default=None, help="JSON path (default bench/results/speedup.json)")
    args = ap.parse_args(argv)
    head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    with tempfile.TemporaryDirectory() as tmp:
        versions = {f"before ({args.baseline})": checkout(args.baseline, Path(tmp) / "before"),
                    f"after ({head} + working tree)": ROOT}
        runs: dict[tuple, list[dict]] = {}  # every run of (scene, version), in round order
        for rep in range(args.repeats):
            for scene in args.scenes:
                for v, (name, folder) in enumerate(versions.items()):
                    # a fresh path per run: `run --summary` does not overwrite a file it did not write
                    r = run(folder, scene, Path(tmp) / f"summary_{rep}_{scene}_{v}.json")
                    print(f"  [{rep + 1}/{args.repeats}] {scene:12s} {name:32s} {r['sim_s_per_wall_s']:.4f} simulated s / wall s "
                          f"(stepping {r['step_wall_s']:.1f} s)", flush=True)
                    runs.setdefault((scene, name), []).append(r)
    best = {key: min(rs, key=lambda r: r["step_wall_s"]) for key, rs in runs.items()}
    rows = []
    for scene in args.scenes:
        before = next(iter(versions))
        base = best[(scene, before)]["sim_s_per_wall_s"]
        for name in versions:
            r = dict(best[(scene, name)], scene=scene, version=name)
            r["speedup"] = r["sim_s_per_wall_s"] / base  # best against best
            if name != before:
                r["round_speedups"] = round_speedups(runs[(scene, before)], runs[(scene, name)])
            rows.append(r)
    data = {"machine": machine(), "date": time.strftime("%Y-%m-%d"), "baseline": args.baseline, "head": head,
            "repeats": args.repeats, "rows": rows}
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(data, indent=1))
    else:
        save_results("speedup", data)
    print(table(rows, args.baseline))


if __name__ == "__main__":
    main()
