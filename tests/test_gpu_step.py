"""The parallel step on a GPU backend: three offloaded tasks per step and one host synchronisation
per frame, counted on Vulkan (lavapipe in CI) with Taichi's kernel profiler, in a process of its own
(the profiler is a ti.init option)."""
import json
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import vulkan_probe

ROOT = Path(__file__).resolve().parents[1]
TINY = ROOT / "tests" / "scenes" / "tiny_wall.toml"

COUNT = r"""
import collections, json, sys
import taichi as ti
from taichi.lang import impl
ti.init(arch=ti.vulkan, kernel_profiler=True, log_level=ti.ERROR, offline_cache_max_size_of_files=1 << 30)
from sim import Simulation, load_scene
sim = Simulation.from_scene(load_scene(sys.argv[1], ['sim.step_loop="parallel"', "sim.frame_rate_hz=1000"]), arch="vulkan")
sim.step_frame()  # compiles; the ball is in the wall from t = 0 on, so bonds break and lists are remade
# every way the host waits for the device: ti.sync, and reading a field (element or to_numpy)
from taichi.lang.field import ScalarField
from taichi.lang.matrix import MatrixField
waits = collections.Counter()
def counting(cls, name):
    real = getattr(cls, name)
    def wrapper(*args, **kwargs):
        waits[name] += 1
        return real(*args, **kwargs)
    setattr(cls, name, wrapper)
    return real
patched = [(cls, name, counting(cls, name)) for cls, name in
           [(type(impl.get_runtime()), "sync"), (ScalarField, "__getitem__"), (MatrixField, "__getitem__"),
            (ScalarField, "to_numpy"), (MatrixField, "to_numpy")]]
ti.profiler.clear_kernel_profiler_info()
frames = 5
for _ in range(frames):
    sim.step_frame()
for cls, name, real in patched:
    setattr(cls, name, real)
ti.sync()
prog = impl.get_runtime().prog
prog.sync_kernel_profiler(); prog.update_kernel_profiler()
tasks = collections.Counter(r.name.rsplit("_", 1)[0] for r in prog.get_kernel_profiler_records())
print(json.dumps({"tasks": dict(tasks), "steps_per_frame": sim.scene.steps_per_frame, "frames": frames,
                  "waits": dict(waits), "builds": int(sim.solver.grid.builds[None]),
                  "broken": int(sim.summary()["bonds_broken"])}))
"""


@pytest.fixture(scope="module")
def counted():
    available, reason = vulkan_probe()
    if not available:
        pytest.fail(f"Taichi's Vulkan backend is not available (install mesa-vulkan-drivers libvulkan1); the probe said: {reason}")
    proc = subprocess.run([sys.executable, "-c", COUNT, str(TINY)], cwd=ROOT, capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_a_step_is_three_offloaded_tasks(counted):
    steps = counted["frames"] * counted["steps_per_frame"]
    step_tasks = {name: n for name, n in counted["tasks"].items() if name.startswith("_step_kernel")}
    assert len(step_tasks) == 3, step_tasks            # three task kinds
    assert all(n == steps for n in step_tasks.values())  # each once per step
    assert counted["builds"] > 1 and counted["broken"] > 0  # remade lists and breaking were part of it


def test_a_frame_needs_one_host_synchronisation(counted):
    assert counted["waits"] == {"sync": counted["frames"]}  # no field read while stepping
    finish = {name: n for name, n in counted["tasks"].items() if name.startswith("_finish")}
    assert finish and all(n == counted["frames"] for n in finish.values())  # the call's close: once per frame
