"""What Taichi's Vulkan kernel launches keep on software Vulkan, with and without sim/vulkan_layer.

    python bench/vulkan_pool_layer.py [--launches 20000] [--out bench/results/vulkan_pool_layer.json]

Each case runs in its own process: a kernel of two parallel loops (a descriptor set each) launched
`--launches` times, a host synchronisation every 200 launches (as a frame's steps end in one); it
samples the process's resident memory and memory mappings after a warm-up fifth and at the end,
and times the launches. Without the layer lavapipe never refuses a descriptor set, so Taichi (which
frees them a pool at a time) keeps every one; on Mesa 25 each is a memory mapping and the process
dies at the kernel's 65,530. `--scene-run` adds `shatterbox run scenes/default.toml --arch vulkan`
without and with the layer.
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
from bench.results_io import RESULTS, mesa_version, stamped, write_results  # noqa: E402

CASE = """
import json, os, sys, time
from sim.runtime import init_taichi
import taichi as ti
init_taichi("vulkan")
launches = int(sys.argv[1])
a = ti.field(ti.f32, 4096)

@ti.kernel
def two_tasks():
    for i in a:
        a[i] += 1.0
    for i in a:
        a[i] *= 0.5

def sample():
    rss = int([l for l in open('/proc/self/status') if l.startswith('VmRSS')][0].split()[1]) / 1024
    return rss, sum(1 for _ in open('/proc/self/maps'))

samples, t0 = {}, None
for n in range(1, launches + 1):
    two_tasks()
    if n % 200 == 0:
        ti.sync()
    if n == launches // 5:
        ti.sync()
        samples["warm"], t0 = sample(), time.perf_counter()
ti.sync()
seconds = time.perf_counter() - t0
samples["end"] = sample()
from sim.vulkan_layer import stats
print(json.dumps({"samples": samples, "us_per_launch": 1e6 * seconds / (launches - launches // 5),
                  "layer_stats": stats()}))
"""


def _last_line(text: str) -> str:
    return (text.strip().splitlines() or ["(no message)"])[-1][:300]


def run_case(layer: bool, launches: int) -> dict:
    """One process's launches; `layer_stats` is what the layer held at the end (all 0 without it:
    a copy the loader never used)."""
    env = {**os.environ, "PYTHONPATH": str(ROOT), "SHATTERBOX_VULKAN_LAYER": "1" if layer else "0"}
    with tempfile.TemporaryDirectory() as tmp:
        script = Path(tmp) / "launches.py"  # a file: Taichi reads a kernel's source
        script.write_text(CASE)
        res = subprocess.run([sys.executable, str(script), str(launches)], capture_output=True, text=True,
                             env=env, timeout=1200, cwd=ROOT)
    case = {"layer": layer, "launches": launches, "exit_code": res.returncode}
    if res.returncode != 0:
        case["error"] = _last_line(res.stderr)
        return case
    out = json.loads(res.stdout.strip().splitlines()[-1])
    (rss0, maps0), (rss1, maps1) = out["samples"]["warm"], out["samples"]["end"]
    counted = launches - launches // 5
    case.update(rss_mb_warm=round(rss0, 1), rss_mb_end=round(rss1, 1),
                kb_per_launch=round(1024 * (rss1 - rss0) / counted, 4), mappings_warm=maps0, mappings_end=maps1,
                us_per_launch=round(out["us_per_launch"], 1), layer_stats=out["layer_stats"])
    return case


def scene_run(layer: bool) -> dict:
    """The default scene's `shatterbox run --arch vulkan`: its exit code, time, steps and bonds broken."""
    env = {**os.environ, "SHATTERBOX_VULKAN_LAYER": "1" if layer else "0"}
    t0 = time.perf_counter()
    res = subprocess.run([sys.executable, "-m", "app", "run", "scenes/default.toml", "--arch", "vulkan"],
                         capture_output=True, text=True, timeout=3600, cwd=ROOT, env=env)
    run = {"layer": layer, "exit_code": res.returncode, "wall_s": round(time.perf_counter() - t0, 1)}
    try:
        summary, _ = json.JSONDecoder().raw_decode(res.stdout[res.stdout.index("{"):])
        run.update({key: summary.get(key) for key in ("steps", "wall_time_s", "bonds_broken", "completed")})
    except ValueError:
        run["error"] = _last_line(res.stderr)
    return run


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--launches", type=int, default=20000)
    p.add_argument("--scene-run", action="store_true", help="also run scenes/default.toml on --arch vulkan")
    p.add_argument("--out", default=str(RESULTS / "vulkan_pool_layer.json"))
    args = p.parse_args(argv)
    import taichi
    cases = []
    for layer in (False, True, False, True):  # alternated: the launch times of a noisy machine
        cases.append(run_case(layer, args.launches))
        print(json.dumps(cases[-1]), flush=True)
    extra = {"default_scene_runs": [scene_run(False), scene_run(True)]} if args.scene_run else {}
    write_results(args.out, stamped(taichi=".".join(map(str, taichi.__version__)), mesa_vulkan_drivers=mesa_version(),
                                    cases=cases, **extra))


if __name__ == "__main__":
    main()
