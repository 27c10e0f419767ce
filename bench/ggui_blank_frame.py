"""GGUI's blank frame: render the 800-cell wall of tests/test_render.py in many fresh offscreen
windows, a few frames each, and count the frames that show only the background, by frame index,
with the viewer's warm-up renders (app/render/viewers.py WARMUP_RENDERS) and without them.

    python bench/ggui_blank_frame.py [--windows 30] [--frames 4] [--arch cpu] [--out bench/results/ggui_blank_frame.json]

On software Vulkan with Taichi on cpu, a window's second render comes out blank now and then, on
Mesa 22.3 lavapipe (12 of 30 windows) and Mesa 25.0 alike (26 of 40, 2026-12-16): GGUI's, not the
driver's; the warm-ups throw the first two away (0 blank frames in either).
"""
from __future__ import annotations

import argparse
import os
import sys
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from bench.results_io import RESULTS, mesa_version, stamped, write_results  # noqa: E402


def count_blank(sim, windows: int, frames: int, warmups: int) -> dict:
    import numpy as np
    import app.render.viewers as viewers
    viewers.WARMUP_RENDERS = warmups
    background = np.round(np.asarray(viewers.BACKGROUND) * 255).astype(int)
    blank = Counter()
    for _ in range(windows):
        viewer = viewers.OffscreenViewer(size=(320, 240), floor=False)
        try:
            for f in range(frames):
                img = viewer.render(sim)
                if np.all(np.abs(img.astype(int) - background) <= 2):
                    blank[f] += 1
        finally:
            viewer.close()
    return {"warmup_renders": warmups, "windows": windows, "frames_per_window": frames,
            "blank_frames_by_index": {str(k): v for k, v in sorted(blank.items())}}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--windows", type=int, default=30)
    p.add_argument("--frames", type=int, default=4)
    p.add_argument("--arch", default="cpu", choices=["cpu", "vulkan"])
    p.add_argument("--out", default=str(RESULTS / "ggui_blank_frame.json"))
    args = p.parse_args(argv)
    os.environ.setdefault("LP_NUM_THREADS", "1")   # as the tests run lavapipe
    from sim import Scene, WallSpec, build_model
    from sim.simulation import Simulation
    scene = Scene(wall=WallSpec(size_m=(1.0, 1.0, 0.08), elements=800, element_radius_m=0.0233, settle_s=0.0))
    sim = Simulation(build_model(scene, with_cells=True), arch=args.arch)
    runs = [count_blank(sim, args.windows, args.frames, w) for w in (0, 2)]
    write_results(args.out, stamped(arch=args.arch, mesa_vulkan_drivers=mesa_version(), runs=runs))


if __name__ == "__main__":
    main()
