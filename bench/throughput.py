"""Throughput: element-steps per second against wall size, the default wall's frame rate with and
without offscreen rendering, and what one Taichi kernel launch costs from Python. Writes
bench/results/throughput.json and docs/img/throughput.png.

    python bench/throughput.py [--sizes 2048,8192,32768,131072] [--steps 200] [--no-render]
                               [--peer] [--peer-steps 20000]

Walls keep the paper's element radius (0.017 m) and depth (0.08 m) and grow in width and height;
they are built without Voronoi cells and without settling (settling is a fixed 0.05 s at the
start, not part of the stepping rate), each hit by one ball so contacts are live.

--peer adds the LAMMPS peer scene's row (bench/peer.py): the engine and LAMMPS BPM with 2 MPI
ranks on the same 2048 centres, bonds and dt = 5e-6 s, run side by side, best of 2 each.
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from sim import Scene, Shot, WallSpec  # noqa: E402
from bench.results_io import figure, machine, save_figure, save_results  # noqa: E402
from sim.build.model import build_model  # noqa: E402
from sim.simulation import Simulation  # noqa: E402

PAPER_ELEMENTS, PAPER_SIDE_M = 2048, 1.0


def wall_for(elements: int) -> Scene:
    side = PAPER_SIDE_M * math.sqrt(elements / PAPER_ELEMENTS)  # the paper's packing density
    return Scene(wall=WallSpec(size_m=(side, side, 0.08), elements=elements, settle_s=0.0),
                 shots=[Shot(time_s=0.0, position_m=(0.0, 0.5 * side, 0.3), velocity_m_s=(0.0, 0.0, -15.0))])


def time_steps(sim, steps: int) -> float:
    sim.step(20)  # compile and warm up
    t0 = time.perf_counter()
    sim.step(steps)
    return (time.perf_counter() - t0) / steps


def launch_overhead(repeats: int = 20000) -> float:
    """Seconds per launch of a kernel that does (almost) nothing: the fixed cost of a step."""
    import taichi as ti
    x = ti.field(ti.f32, 1)

    @ti.kernel
    def tiny():
        for i in range(1):
            x[i] += 1.0

    tiny()
    ti.sync()
    t0 = time.perf_counter()
    for _ in range(repeats):
        tiny()
    ti.sync()
    return (time.perf_counter() - t0) / repeats


def render_rate(frames: int = 6):
    """The default scene's seconds per frame: stepping only, and stepping + 1280x720 offscreen render."""
    from app.render.viewers import OffscreenViewer
    from sim import load_scene
    sim = Simulation.from_scene(load_scene(ROOT / "scenes" / "default.toml"), with_cells=True)
    viewer = OffscreenViewer(size=(1280, 720))
    viewer.render(sim)  # opens the window, compiles
    step_s = render_s = 0.0
    for _ in range(frames):
        t0 = time.perf_counter()
        sim.step_frame()
        t1 = time.perf_counter()
        viewer.render(sim)
        render_s += time.perf_counter() - t1
        step_s += t1 - t0
    viewer.close()
    return {"frames": frames, "steps_per_frame": sim.scene.steps_per_frame, "step_s_per_frame": step_s / frames,
            "render_s_per_frame": render_s / frames,
            "frames_per_s_run_only": frames / step_s, "frames_per_s_with_render": frames / (step_s + render_s),
            "real_time_factor_run_only": frames / sim.scene.sim.frame_rate_hz / step_s}


def plot(rows, path):
    fig, ax = figure(figsize=(6, 4))
    n = [r["elements"] for r in rows]
    ax.loglog(n, [r["element_steps_per_s"] for r in rows], "o-", label="element-steps / s")
    ax.set_xlabel("elements")
    ax.set_ylabel("element-steps per second")
    ax.set_title("EDEM stepping on arch cpu (2 cores)")
    ax.grid(True, which="both", alpha=0.3)
    save_figure(fig, path)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="2048,8192,32768,131072", help="comma-separated element counts")
    ap.add_argument("--steps", type=int, default=200, help="timed steps per size")
    ap.add_argument("--no-render", action="store_true", help="skip the offscreen-render frame rate")
    ap.add_argument("--peer", action="store_true", help="add the LAMMPS peer scene, side by side with LAMMPS (bench/peer.py)")
    ap.add_argument("--peer-steps", type=int, default=20000, help="steps of the peer runs")
    args = ap.parse_args(argv)
    rows = []
    for n in [int(s) for s in args.sizes.split(",")]:
        t0 = time.perf_counter()
        model = build_model(wall_for(n), with_cells=False)
        build_s = time.perf_counter() - t0
        sim = Simulation(model)
        per_step = time_steps(sim, args.steps if n < 100_000 else max(20, args.steps // 4))
        rows.append({"elements": model.n_elements, "bonds": model.n_bonds, "build_s": build_s,
                     "step_s": per_step, "element_steps_per_s": model.n_elements / per_step,
                     "dt_s": sim.dt, "real_time_factor": sim.dt / per_step})
        print(f"{model.n_elements:8d} elements {model.n_bonds:9d} bonds: {1e3 * per_step:8.2f} ms/step, "
              f"{model.n_elements / per_step:,.0f} element-steps/s, {sim.dt / per_step:.4f} x real time "
              f"(build {build_s:.1f} s)", flush=True)
    overhead = launch_overhead()
    print(f"one near-empty kernel launch: {1e6 * overhead:.1f} us", flush=True)
    out = {"machine": machine(), "arch": "cpu",
           "walls": rows, "kernel_launch_s": overhead}
    if args.peer:
        from bench.peer import side_by_side
        out["lammps_peer"] = side_by_side(args.peer_steps)
    if not args.no_render:
        out["default_scene_frames"] = render_rate()
        print(f"default scene: {out['default_scene_frames']}", flush=True)
    save_results("throughput", out)
    plot(rows, ROOT / "docs" / "img" / "throughput.png")
    print("wrote bench/results/throughput.json and docs/img/throughput.png")


if __name__ == "__main__":
    main()
