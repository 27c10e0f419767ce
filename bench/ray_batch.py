"""The batch's two executors side by side: `shatterbox batch BATCH --jobs N --overwrite` with
`--executor local`, then `--executor ray` (a local Ray that the batch starts and stops), then local
again, one after the other; the wall time of each, and whether their tables agree on every physics
column (app.commands.batch.report.PHYSICS_COLUMNS: same seeds, so they must match exactly). The
second local batch is the fair baseline: the first may pay for caches a fresh checkout builds once
(Taichi's kernels, the walls' packings).

    python bench/ray_batch.py [--batch scenes/batch_maps.toml] [--jobs 2] [--out-root /tmp]

Records into OUT_ROOT/bm_local and OUT_ROOT/bm_ray; writes bench/results/ray_batch.json.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from app.commands.batch.report import PHYSICS_COLUMNS  # noqa: E402
from bench.results_io import save_results, stamped  # noqa: E402


def run(batch: str, jobs: int, out: Path, executor: str) -> dict:
    command = [sys.executable, "-m", "app", "batch", batch, "--jobs", str(jobs), "--out", str(out), "--quiet",
               "--overwrite", "--executor", executor]
    t0 = time.perf_counter()
    proc = subprocess.run(command, cwd=ROOT, capture_output=True, text=True)
    wall_s = time.perf_counter() - t0
    rows = json.loads((out / "summary.json").read_text()) if (out / "summary.json").is_file() else []
    print(f"{executor}: exit {proc.returncode} in {wall_s:.1f} s\n{proc.stderr.strip()}", file=sys.stderr)
    return {"exit_code": proc.returncode, "wall_s": round(wall_s, 1), "rows": rows,
            "run_time_s_sum": round(sum(r.get("run_time_s") or 0 for r in rows), 1)}


def differences(local: list, ray: list) -> list:
    """'run: column local != ray' for every physics value that differs (and for a missing run)."""
    found = []
    by_run = {r["run"]: r for r in ray}
    for row in local:
        other = by_run.get(row["run"])
        if other is None:
            found.append(f"{row['run']}: missing from the ray table")
            continue
        found += [f"{row['run']}: {c} {row.get(c)!r} != {other.get(c)!r}" for c in PHYSICS_COLUMNS
                  if row.get(c) != other.get(c)]
    return found + [f"{r}: missing from the local table" for r in by_run.keys() - {r["run"] for r in local}]


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--batch", default="scenes/batch_maps.toml")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out-root", default="/tmp")
    args = ap.parse_args()
    root = Path(args.out_root)
    local = run(args.batch, args.jobs, root / "bm_local", "local")
    ray = run(args.batch, args.jobs, root / "bm_ray", "ray")
    again = run(args.batch, args.jobs, root / "bm_local", "local")
    diff = differences(local["rows"], ray["rows"]) + differences(local["rows"], again["rows"])
    result = stamped(batch=args.batch, jobs=args.jobs, runs=len(local["rows"]),
                     local={k: v for k, v in local.items() if k != "rows"},
                     ray={k: v for k, v in ray.items() if k != "rows"},
                     local_again={k: v for k, v in again.items() if k != "rows"},
                     ray_overhead_s=round(ray["wall_s"] - again["wall_s"], 1),
                     physics_columns=list(PHYSICS_COLUMNS), tables_match=not diff, differences=diff)
    path = save_results("ray_batch", result)
    print(json.dumps(result, indent=1))
    print(f"wrote {path}", file=sys.stderr)
    return 0 if not diff and local["exit_code"] == ray["exit_code"] == again["exit_code"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
