"""Run the benchmarks behind BENCHMARKS.md's tables, one subprocess each, then re-make the tables.

    python bench/all.py [--quick] [--only stability,throughput,skipping,work_precision]

Full run (no --quick): each script writes its bench/results/<name>.json and docs/img/<name>.png,
then `python bench/report.py` rewrites the marked blocks of BENCHMARKS.md. Expect an hour or more
on the 2-core development machine (work_precision took 5 minutes in its last run; throughput's
131k-element wall takes nearly 5 minutes to build), with nothing else running, or the timings mean
little.

--quick: a smoke test that leaves the committed results, plots and BENCHMARKS.md alone:
    stability       skipped: its --quick has no --out and would overwrite bench/results/stability.json
                    and docs/img/stability_dt.png
    throughput      skipped: it has no --quick (nor --out)
    skipping        --quick --out TMP/skipping.json (the plot goes beside it)
    work_precision  --quick --out TMP/work_precision.json (the plot goes beside it)
and report.py then renders TMP's JSON into a copy, TMP/BENCHMARKS.md, to show what the blocks
would look like. TMP is a new temporary folder, printed at the end.

Scripts run in this order: stability, throughput, skipping, work_precision (regroup.py,
reproduce.py, sleep_threshold.py, peer.py (or throughput.py --peer, with LAMMPS installed) and the
two that compare against an older checkout, compile_once.py and speedup.py, are not part of it;
run them by hand). A script that fails does not stop the others;
the exit status is 1 if any failed (or report.py did), 0 otherwise.
"""
from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BENCH = ROOT / "bench"
ORDER = ["stability", "throughput", "skipping", "work_precision"]

# what --quick does with each script: the arguments to pass, or None and why it is skipped
# (every script here writes its JSON and PNG only at the end, so a failed run leaves the old ones)
QUICK = {
    "stability": (None, "its --quick has no --out and would overwrite bench/results/stability.json and "
                        "docs/img/stability_dt.png"),
    "throughput": (None, "it has no --quick (nor --out)"),
    "skipping": (lambda tmp: ["--quick", "--out", str(tmp / "skipping.json")], ""),
    "work_precision": (lambda tmp: ["--quick", "--out", str(tmp / "work_precision.json")], ""),
}


def parse_only(text: str | None) -> list[str]:
    if not text:
        return list(ORDER)
    names = [n.strip().replace("-", "_") for n in text.split(",") if n.strip()]
    unknown = [n for n in names if n not in ORDER]
    if unknown:
        raise argparse.ArgumentTypeError(f"unknown benchmark(s) {', '.join(unknown)}; choose from {', '.join(ORDER)}")
    return [n for n in ORDER if n in names]  # always in the usual order


def fmt_s(seconds: float) -> str:
    m, s = divmod(seconds, 60.0)
    return f"{int(m)} min {s:.0f} s" if m else f"{s:.1f} s"


def run(cmd: list[str]) -> tuple[int, float]:
    t0 = time.perf_counter()
    rc = subprocess.run(cmd, cwd=ROOT).returncode
    return rc, time.perf_counter() - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 epilog="\n\n".join(__doc__.split("\n\n")[1:]),
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true",
                    help="smoke-test the scripts that can run quickly without touching the committed results "
                         "(see below)")
    ap.add_argument("--only", type=parse_only, default=None, metavar="NAMES",
                    help=f"comma-separated subset of {','.join(ORDER)} (default: all)")
    args = ap.parse_args(argv)
    names = args.only or list(ORDER)

    tmp = Path(tempfile.mkdtemp(prefix="shatterbox_bench_quick_")) if args.quick else None
    failed, t_all = [], time.perf_counter()
    for i, name in enumerate(names, 1):
        extra = []
        if args.quick:
            make_args, why = QUICK[name]
            if make_args is None:
                print(f"[{i}/{len(names)}] {name}: skipped in --quick mode: {why}", flush=True)
                continue
            extra = make_args(tmp)
        cmd = [sys.executable, str(BENCH / f"{name}.py"), *extra]
        print(f"[{i}/{len(names)}] {name}: {' '.join([Path(cmd[0]).name, *cmd[1:]])}", flush=True)
        rc, took = run(cmd)
        print(f"[{i}/{len(names)}] {name}: {'done' if rc == 0 else f'FAILED (exit {rc})'} in {fmt_s(took)}", flush=True)
        if rc != 0:
            failed.append(name)

    report = [sys.executable, str(BENCH / "report.py")]
    if args.quick:
        shutil.copyfile(ROOT / "BENCHMARKS.md", tmp / "BENCHMARKS.md")
        report += ["--results", str(tmp), "--doc", str(tmp / "BENCHMARKS.md")]
    print(f"report: {' '.join([Path(report[0]).name, *report[1:]])}", flush=True)
    rc, took = run(report)
    print(f"report: {'done' if rc == 0 else f'FAILED (exit {rc})'} in {fmt_s(took)}", flush=True)
    if rc != 0:
        failed.append("report")

    print(f"all: {fmt_s(time.perf_counter() - t_all)}"
          + (f"; failed: {', '.join(failed)}" if failed else "; every script succeeded")
          + (f"; quick results and the rendered copy are in {tmp}" if tmp else ""), flush=True)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
