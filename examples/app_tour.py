"""A minute with the app, scripted: start the real `shatterbox app` window on a virtual display
(Xvfb), drive it with xdotool through the README's steps (paint a shape, look at the levels, fire,
record) and save a screenshot of each step, plus the window's frame rate and the simulation's
real-time factor as the app reports them.

    python examples/app_tour.py [--scene scenes/default.toml] [--out docs/img] [--size 1280x720]

Needs Xvfb, xdotool and Vulkan (Debian: xvfb xdotool mesa-vulkan-drivers libvulkan1). Writes
OUT/app_step_{1_start,2_painted,3_levels,4_breaking,5_after}.jpg and OUT/app_tour.json.
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from tests.tools.xdriver import AppDriver, VirtualDisplay  # noqa: E402


class Tour(AppDriver):
    def __init__(self, scene: str, size: tuple, work: Path, display):
        super().__init__([scene, "--paused", "--size", f"{size[0]}x{size[1]}"], display, work, startup_timeout=600)

    def screenshot(self, path: Path):
        before = self.status()["last_screenshot"]
        self.key("s")
        shot = self.wait_for(lambda s: s["last_screenshot"] != before)["last_screenshot"]
        from PIL import Image
        Image.open(shot).convert("RGB").save(path, quality=85)
        print(f"  {path}")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scene", default="scenes/default.toml")
    p.add_argument("--out", default="docs/img", help="folder for the screenshots and app_tour.json")
    p.add_argument("--size", default="1280x720", help="window size WxH")
    p.add_argument("--watch-s", type=float, default=60.0, help="wall seconds to let the break play out")
    args = p.parse_args(argv)
    size = tuple(int(v) for v in args.size.split("x"))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    display = VirtualDisplay()
    work = Path(tempfile.mkdtemp(prefix="app_tour_"))
    t0 = time.time()
    tour = Tour(args.scene, size, work, display)
    report = {"scene": args.scene, "size": list(size), "startup_s": round(time.time() - t0, 1)}
    try:
        tour.move(size[0] - 20, 20)
        tour.screenshot(out / "app_step_1_start.jpg")
        # paint the outline of an arch that must survive: up the left side, across, down the right
        tour.key("p")
        strokes = [[(0.1, v) for v in (0.05, 0.3, 0.55, 0.65)] + [(u, 0.65) for u in (0.3, 0.5, 0.7, 0.9)]
                   + [(0.9, v) for v in (0.55, 0.3, 0.05)]]
        for _ in range(3):  # widen the brush: a few presses of ]
            tour.key("bracketright")
        regroups = tour.status()["regroups"]
        for stroke in strokes:
            tour.move(*tour.wall_pixel(*stroke[0]))
            tour.xdo("mousedown", "1")
            for a, b in zip(stroke, stroke[1:]):
                for t in (0.25, 0.5, 0.75, 1.0):
                    tour.move(*tour.wall_pixel(a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])))
                    time.sleep(0.05)
            tour.xdo("mouseup", "1")
        s = tour.wait_for(lambda s: s["regroups"] > regroups)
        report["after_paint"] = {k: s[k] for k in ("hard_fraction", "levels", "regroups")}
        tour.screenshot(out / "app_step_2_painted.jpg")
        tour.key("m")  # map -> fragment -> level
        tour.key("m")
        tour.screenshot(out / "app_step_3_levels.jpg")
        tour.key("f")
        tour.key("v")
        tour.key("space")
        tour.move(*tour.wall_pixel(0.5, 0.85))  # the brittle top
        tour.xdo("click", "1")
        s = tour.wait_for(lambda s: s["balls_fired"] == 1 and s["bonds_broken"] > 100, timeout=600)
        tour.move(*tour.wall_pixel(0.25, 0.8))
        tour.xdo("click", "1")
        time.sleep(5)
        tour.key("m")  # level -> strength -> material: the stone look
        tour.key("m")
        tour.screenshot(out / "app_step_4_breaking.jpg")
        time.sleep(args.watch_s)
        s = tour.status()
        report["while_running"] = {k: s[k] for k in ("window_fps", "real_time_factor", "sim_time_s", "bonds_broken",
                                                     "fragments", "shape_iou", "elements", "bonds")}
        tour.screenshot(out / "app_step_5_after.jpg")
        tour.key("v")
        rec = tour.wait_for(lambda s: s["last_recording"])["last_recording"]
        report["recording"] = rec
        tour.xdo("key", "Escape")
        report["exit_code"] = tour.proc.wait(timeout=120)
    finally:
        tour.close()
        display.close()
    (out / "app_tour.json").write_text(json.dumps(report, indent=1))
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
