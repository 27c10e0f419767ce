"""App soak: the real `shatterbox app` window on a virtual display (Xvfb), driven with xdotool
through every kind of action in a loop for a set time, while the app process' resident memory
(VmRSS in /proc/PID/status) is sampled.

    python bench/app_soak.py [--minutes 10] [--scene scenes/default.toml] [--size 1280x900]
                             [--out bench/results/app_soak.json]

One round: fire mode and two clicks on the wall (playing), a paint stroke (regroups), the map
edits clear / invert / fill (each regroups), the next of maps/*.png by a click on its panel button,
a recording of a few simulated frames (V ... V), the next colour mode, debris on or off, clear the
balls, reset the wall. Rounds repeat until the time is up; then Esc, which must quit with exit
code 0. The maps are loaded with the mouse because GGUI (Taichi 1.7) delivers no key events for
digits: the keys 1-9 never reach the app. The panel's map buttons are found once, in a screenshot
taken with no message lines above them (`panel_widgets`); the window is 900 px tall so all nine fit.

Writes the JSON with the RSS samples, the RSS at start, after the warm-up (the end of the first
round: every kernel, the recording window and the video writer exist by then) and at the end, the
growth since the warm-up, the actions done by kind, and every error: a line the app printed with
"error" or a traceback in it, an action the app did not answer in time, or a bad exit code.
`passed` is growth < --max-growth-mb (100) with no error. Exit status 0 when passed, 1 otherwise.
Needs Xvfb, xdotool and Vulkan (Debian: xvfb xdotool mesa-vulkan-drivers libvulkan1).

On Mesa 22.3 lavapipe (Debian 12's) it does not pass: the app's memory grows ~6 MB/s, ~0.3 MB per
GGUI draw call per frame, whatever the app does (bench/ggui_draw_leak.py shows it without the app;
bench/results/app_soak_mesa22.json: +3731 MB). On Mesa 25.0 (bookworm-backports) it passes: +80.7 MB
after the warm-up in 10 minutes, 408 actions, no error (2026-12-16), the ~7.5 MB/min being GGUI's
descriptor sets (0.004 MB per draw call per frame); with sim/vulkan_layer, which lets Taichi free
them, +10.4 MB, 480 actions, no error (bench/results/app_soak.json, 2026-12-25).
"""
from __future__ import annotations

import argparse
import itertools
import json
import sys
import tempfile
import threading
import time
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from bench.results_io import RESULTS, mesa_version, stamped  # noqa: E402
from tests.tools.xdriver import AppDriver, VirtualDisplay  # noqa: E402

ERROR_WORDS = ("error", "traceback", "segmentation fault", "exception")
MAP_BUTTON_X = 20   # window pixels: inside every panel button (they start at x = 8)


def panel_widgets(img, panel_w: int) -> list[tuple[str, int, int]]:
    """(kind, top, bottom) of the panel's widget rows in a screenshot, top down: "button" (a blue box
    the width of its label), "slider" (a blue box across the panel) or "checkbox" (a blue square)."""
    import numpy as np
    px = np.asarray(img, dtype=int)[:, 6:panel_w - 16]
    blue = (px[..., 2] - px[..., 0] > 25) & (px[..., 2] > 60)
    count = blue.sum(axis=1)
    kinds = np.where(count >= 0.6 * blue.shape[1], 2, np.where(count > 30, 1, np.where(count > 6, 3, 0)))
    rows, y = [], 0
    while y < len(kinds):
        if kinds[y]:
            top = y
            while y < len(kinds) and kinds[y]:
                y += 1
            if y - top >= 8:
                rows.append(({1: "button", 2: "slider", 3: "checkbox"}[int(np.bincount(kinds[top:y]).argmax())],
                             top, y - 1))
        y += 1
    return rows


def map_button_rows(rows, height: int) -> list[int]:
    """Centre y of each map button seen whole: the buttons after the map section's four edit
    buttons and its two sliders (app/sandbox/panel.py lays them out in that order)."""
    kinds = [k for k, _, _ in rows]
    for i in range(6, len(rows)):
        if kinds[i - 6:i] == ["button"] * 4 + ["slider"] * 2:
            out = []
            for kind, top, bottom in rows[i:]:
                if kind != "button" or bottom >= height - 2:
                    break
                out.append((top + bottom) // 2)
            return out
    return []


def rss_mb(pid: int) -> float:
    """Resident set size of a process, MB (VmRSS of /proc/PID/status, in kB)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    raise RuntimeError(f"no VmRSS for process {pid}")


class Soak(AppDriver):
    """The app with its output drained (a full pipe would block it) and its memory sampled."""

    def __init__(self, args: list, display, workdir: Path, sample_s: float):
        self.t0 = time.time()
        self.samples: list[tuple[float, float]] = []   # (s since start, RSS MB)
        self.output: list[str] = []
        self.actions: Counter = Counter()
        self.errors: list[str] = []
        self._stop = threading.Event()
        super().__init__(args, display, workdir, startup_timeout=600)
        threading.Thread(target=self._drain, daemon=True).start()
        self._sampler = threading.Thread(target=self._sample, args=(sample_s,), daemon=True)
        self._sampler.start()

    def _drain(self):
        for line in self.proc.stdout:
            self.output.append(line.rstrip("\n"))

    def _sample(self, every: float):
        while not self._stop.is_set() and self.proc.poll() is None:
            try:
                self.samples.append((round(time.time() - self.t0, 1), round(rss_mb(self.proc.pid), 1)))
            except (OSError, RuntimeError):  # the process is gone
                return
            self._stop.wait(every)

    def stop_sampling(self):
        self._stop.set()
        self._sampler.join(timeout=10)

    def rss_now(self) -> float:
        return round(rss_mb(self.proc.pid), 1)

    # --- actions, each waiting for the app to show it was done ------------------------------------
    def fire(self, clicks: int, points):
        self.key("f")
        if self.status()["paused"]:
            self.key("space")
        for _ in range(clicks):
            fired = self.status()["balls_fired"]
            self.move(*self.wall_pixel(*next(points)))
            self.xdo("click", "1")
            self.wait_for(lambda s: s["balls_fired"] > fired)
            self.actions["fire"] += 1

    def regrouping(self, kind: str, do):
        before = self.status()["regroups"]
        do()
        self.wait_for(lambda s: s["regroups"] > before)
        self.actions[kind] += 1

    def paint_stroke(self, v: float):
        self.key("p")

        def stroke():
            self.move(*self.wall_pixel(0.15, v))
            self.xdo("mousedown", "1")
            for u in (0.3, 0.45, 0.6, 0.75, 0.85):
                self.move(*self.wall_pixel(u, v))
                time.sleep(0.05)
            self.xdo("mouseup", "1")
        self.regrouping("paint", stroke)

    def record(self, frames: int):
        if self.status()["paused"]:
            self.key("space")
        before = self.status()["last_recording"]
        self.key("v")
        start = self.wait_for(lambda s: s["recording"])["sim_frames"]
        self.wait_for(lambda s: s["sim_frames"] >= start + frames, timeout=180)
        self.key("v")
        rec = self.wait_for(lambda s: s["last_recording"] != before and not s["recording"])["last_recording"]
        if rec["frames"] < frames:
            self.errors.append(f"a recording has {rec['frames']} frames, fewer than the {frames} simulated")
        self.actions["record"] += 1

    def quiet(self, timeout: float = 30.0) -> dict:
        """Wait until no message line is on the panel (they shift the widgets below them)."""
        return self.wait_for(lambda s: not s["messages"], timeout=timeout)

    def screenshot(self):
        from PIL import Image
        before = self.status()["last_screenshot"]
        self.key("s")
        path = self.wait_for(lambda s: s["last_screenshot"] != before)["last_screenshot"]
        return Image.open(path).convert("RGB")

    def find_map_buttons(self, maps: list[str], panel_fraction: float):
        self.quiet()
        img = self.screenshot()
        self.map_rows = map_button_rows(panel_widgets(img, int(panel_fraction * img.width)), img.height)
        self.maps = maps[:len(self.map_rows)]
        if not self.maps:
            raise RuntimeError("no map button found on the panel")

    def load_map(self, k: int):
        """Click the k-th map button (cycling) and check that map was loaded."""
        name = self.maps[k % len(self.maps)]
        self.quiet()
        self.move(MAP_BUTTON_X, self.map_rows[k % len(self.maps)])
        self.regrouping("load_map", lambda: self.xdo("click", "1"))
        said = " ".join(self.status()["messages"])
        if f"loaded {name}" not in said:
            self.errors.append(f"clicked the button of {name}, the app said: {said!r}")

    def reset(self):
        # the clock goes back (a reset also re-arms the scene's scripted shots, which may break the
        # wall again at once, so the bonds are not a sign) and the app says so
        before = self.status()["sim_time_s"]
        self.key("r")
        self.wait_for(lambda s: s["sim_time_s"] < before and any("reset to the initial wall" in m for m in s["messages"]))
        self.actions["reset"] += 1

    def simple(self, kind: str, key: str):
        self.key(key)
        self.actions[kind] += 1


def one_round(app: Soak, k: int, points):
    app.fire(2, points)
    app.paint_stroke(0.2 + 0.6 * ((k * 0.37) % 1.0))
    for edit in ("c", "i", "l"):
        app.regrouping("map_edit", lambda: app.key(edit))
    app.load_map(k)
    app.record(frames=2)
    app.simple("colour_mode", "m")
    app.simple("debris_toggle", "d")
    app.simple("clear_balls", "x")
    app.reset()


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--minutes", type=float, default=10.0, help="how long to keep doing rounds")
    p.add_argument("--scene", default="scenes/default.toml")
    p.add_argument("--size", default="1280x900", help="window size WxH (900 px: the panel shows every map button)")
    p.add_argument("--sample-s", type=float, default=2.0, help="seconds between RSS samples")
    p.add_argument("--max-growth-mb", type=float, default=100.0)
    p.add_argument("--out", default=str(RESULTS / "app_soak.json"))
    args = p.parse_args(argv)
    size = tuple(int(v) for v in args.size.split("x"))
    work = Path(tempfile.mkdtemp(prefix="app_soak_"))
    display = VirtualDisplay()
    app = Soak([args.scene, "--paused", "--size", f"{size[0]}x{size[1]}"], display, work, args.sample_s)
    startup_s = time.time() - app.t0
    rss_start = app.rss_now()
    rss_warm, rounds, exit_code = None, 0, None
    # wall points to fire at, (u, v) on the front face: a fixed cycle, so runs compare
    points = itertools.cycle([(0.3, 0.6), (0.7, 0.4), (0.5, 0.8), (0.4, 0.3), (0.6, 0.55)])
    end = app.t0 + startup_s + 60.0 * args.minutes
    try:
        from app.sandbox.panel import PANEL
        app.find_map_buttons(sorted(m.name for m in (ROOT / "maps").glob("*.png")), PANEL[2])
        while time.time() < end:
            one_round(app, rounds, points)
            rounds += 1
            if rss_warm is None:
                rss_warm, warm_s = app.rss_now(), time.time() - app.t0
        rss_end = app.rss_now()
        app.xdo("key", "Escape")
        exit_code = app.proc.wait(timeout=120)
        if exit_code != 0:
            app.errors.append(f"the app exited with code {exit_code}")
    except (AssertionError, OSError, RuntimeError) as exc:  # the app did not answer, or died
        app.errors.append(f"{type(exc).__name__}: {str(exc)[-2000:]}")
        rss_end = app.samples[-1][1] if app.samples else None
    finally:
        app.stop_sampling()
        app.close()
        display.close()
    time.sleep(0.5)  # the drain thread reads what the app printed last
    app.errors += [f"app printed: {line}" for line in app.output if any(w in line.lower() for w in ERROR_WORDS)]
    duration_s = (app.samples[-1][0] if app.samples else 0.0) - startup_s
    growth = None if rss_warm is None or rss_end is None else round(rss_end - rss_warm, 1)
    result = stamped(**{
        "scene": args.scene, "window_size": list(size), "mesa_vulkan_drivers": mesa_version(),
        "startup_s": round(startup_s, 1), "duration_s": round(duration_s, 1), "rounds": rounds,
        "actions": dict(app.actions), "actions_total": sum(app.actions.values()),
        "rss_start_mb": rss_start, "rss_after_warmup_mb": rss_warm,
        "warmup_end_s": None if rss_warm is None else round(warm_s, 1),
        "rss_end_mb": rss_end, "rss_max_mb": max((r for _, r in app.samples), default=None),
        "growth_since_warmup_mb": growth,
        "growth_since_start_mb": None if rss_end is None else round(rss_end - rss_start, 1),
        "max_growth_mb": args.max_growth_mb,
        "exit_code": exit_code, "errors": app.errors,
        "passed": growth is not None and growth < args.max_growth_mb and not app.errors,
        "app_output_tail": app.output[-30:],
        "rss_samples": app.samples,   # (s since the app started, MB)
    })
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=1))
    print(json.dumps({k: v for k, v in result.items() if k not in ("rss_samples", "app_output_tail")}, indent=1))
    print(f"wrote {out}")
    return 0 if result["passed"] else 1


if __name__ == "__main__":
    sys.exit(main())
