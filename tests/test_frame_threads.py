"""The serial loop's frame shared between two threads gives the one-thread loop's state bit for bit:
every loop index writes only its own outputs, so which thread takes which chunk cannot change a
result, and the spin barriers order the loops as the parallel kernel's task boundaries do.

The two-thread run is a subprocess with SHATTERBOX_CPU_THREADS=2: the suite's own processes run
Taichi on one thread each (conftest.py), where the threaded loop is never chosen; the one-thread
run is made here, in the suite's process."""
import json
import os
import subprocess
import sys

from conftest import ROOT, SCENES

# the tiny wall hit hard enough to break bonds, sleeping and waking included, every loop shared
# (no minimum wall size), then a ball fired into the broken wall: two launches of frames
OVERRIDES = ["sim.frame_loop_min_elements=0", "shots[0].velocity_m_s=[0, 0, -40]", "sim.frame_rate_hz=200"]
SCRIPT = r"""
import json, sys
import numpy as np
from sim import Simulation, load_scene
from sim.step.runtime import init_taichi


def run(scene, overrides):
    sim = Simulation.from_scene(load_scene(scene, overrides), arch="cpu")
    for _ in range(6):
        sim.step_frame()
    sim.fire([0.05, 0.1, 0.2], [0.0, 0.0, -20.0], radius_m=0.04)
    for _ in range(4):
        sim.step_frame()
    s = sim.summary()
    return {"threads": s["frame_loop_threads"], "loop": s["step_loop"], "broken": s["bonds_broken"],
            "asleep": s["elements_asleep"], "steps": sim.state.steps,
            "state": {k: np.ascontiguousarray(v).tobytes().hex() for k, v in sim.state.to_numpy().items()}}


if __name__ == "__main__":
    init_taichi("cpu")
    out = run(sys.argv[1], json.loads(sys.argv[2]))
    # the same wall under the default frame_loop_min_elements (256): one thread
    small = Simulation.from_scene(load_scene(sys.argv[1]), arch="cpu")
    out["small_wall_threads"] = small.summary()["frame_loop_threads"]
    print(json.dumps(out))
"""


def test_two_threads_give_the_one_thread_state_bit_for_bit():
    env = dict(os.environ, SHATTERBOX_CPU_THREADS="2", PYTHONPATH=str(ROOT))
    scene = str(SCENES / "tiny_wall.toml")
    proc = subprocess.run([sys.executable, "-c", SCRIPT, scene, json.dumps(OVERRIDES + ["sim.frame_loop_threads=2"])],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    two = json.loads(proc.stdout.strip().splitlines()[-1])
    namespace = {}
    exec(compile(SCRIPT, "frame_threads_script", "exec"), namespace)  # run() without its __main__ part
    one = namespace["run"](scene, OVERRIDES + ["sim.frame_loop_threads=1"])
    assert (one["loop"], one["threads"]) == ("serial", 1)
    assert (two["loop"], two["threads"]) == ("serial", 2)
    assert one["broken"] > 0 and one["steps"] == two["steps"]  # a real break-up, the same steps
    differing = [k for k in one["state"] if one["state"][k] != two["state"][k]]
    assert not differing, f"state arrays that differ between one and two threads: {differing}"
    assert (one["broken"], one["asleep"]) == (two["broken"], two["asleep"])
    assert two["small_wall_threads"] == 1  # below sim.frame_loop_min_elements a barrier costs more than it splits
