"""Drive the real app window on a virtual X display: Xvfb for the screen, xdotool for the mouse and
keys, the app's `--status-file` to see what it did. The tests (tests/test_app.py) and the scripted
tour (examples/app_tour.py) both use it.

    with VirtualDisplay() as display:
        app = AppDriver(["scenes/default.toml", "--paused"], display, workdir)
        app.key("p"); app.move(400, 300); ...
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]   # the repository: the app runs there, as from a shell


class VirtualDisplay:
    """An Xvfb server for as long as the `with` block; `str()` of it is the DISPLAY value."""

    def __init__(self, screen: str = "1600x1000x24"):
        read, write = os.pipe()
        self.proc = subprocess.Popen(["Xvfb", "-displayfd", str(write), "-screen", "0", screen, "-nolisten", "tcp"],
                                     pass_fds=(write,), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        os.close(write)
        self._pipe = read
        number = b""
        while not number.endswith(b"\n"):  # Xvfb writes the display number once it accepts clients
            chunk = os.read(read, 16)
            if not chunk:
                raise RuntimeError("Xvfb did not start")
            number += chunk
        self.name = f":{number.decode().strip()}"

    def __str__(self):
        return self.name

    def close(self):
        self.proc.terminate()  # the pipe stays open until here: Xvfb exits if it cannot write to it
        self.proc.wait(timeout=10)
        os.close(self._pipe)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class AppDriver:
    """One `shatterbox app ARGS --status-file ... --out-dir OUT` process on `display`."""

    def __init__(self, args: list, display, workdir: Path, startup_timeout: float = 240.0):
        self.env = {**os.environ, "DISPLAY": str(display)}
        self.status_path = Path(workdir) / "status.json"
        self.out = Path(workdir) / "out"
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "app", "app", *map(str, args), "--status-file", str(self.status_path),
             "--out-dir", str(self.out)],
            cwd=ROOT, env=self.env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        self.wait_for(lambda s: s["frame"] >= 5, timeout=startup_timeout)
        wid = self.xdo("search", "--sync", "--name", "Shatterbox").split()[0]
        geometry = self.xdo("getwindowgeometry", wid)
        x, y = geometry.split("Position:")[1].split("(")[0].strip().split(",")
        self.origin = int(x), int(y)

    def xdo(self, *args) -> str:
        return subprocess.run(["xdotool", *args], env=self.env, capture_output=True, text=True, timeout=30,
                              check=True).stdout

    def status(self) -> dict:
        return json.loads(self.status_path.read_text())

    def wait_for(self, condition, timeout: float = 60.0) -> dict:
        """The first status for which condition(status) holds; AssertionError after timeout s."""
        end = time.time() + timeout
        while time.time() < end:
            if self.proc.poll() is not None:
                raise AssertionError(f"the app exited ({self.proc.returncode}):\n{self.proc.stdout.read()}")
            try:
                s = self.status()
                if condition(s):
                    return s
            except (OSError, ValueError):  # not written yet, or being replaced
                pass
            time.sleep(0.2)
        raise AssertionError(f"timed out; last status: {self.status() if self.status_path.exists() else None}")

    def wall_pixel(self, u: float, v: float):
        """Window pixel (x, y from the top) of the point (u, v) in [0, 1]^2 of the wall's front face,
        seen by the app's camera now (both from its status)."""
        from app.render.orbit import OrbitCamera
        s = self.status()
        lo, hi = s["wall_box_m"]
        point = [lo[0] + u * (hi[0] - lo[0]), lo[1] + v * (hi[1] - lo[1]), hi[2]]
        return OrbitCamera(**s["camera"]).camera().project([point], tuple(s["window_size"]))[0]

    def move(self, x, y):
        """Move the mouse to window pixel (x, y)."""
        self.xdo("mousemove", str(self.origin[0] + int(x)), str(self.origin[1] + int(y)))

    def key(self, name: str, settle: float = 0.6):
        """Press a key and wait until the window has drawn a few frames since."""
        frame = self.status()["frame"]
        self.xdo("key", name)
        self.wait_for(lambda s: s["frame"] > frame + 2)
        time.sleep(settle)

    def close(self):
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(timeout=10)
