"""Shared fixtures: the Taichi backend each physics test runs on, and scene helpers.

Physics tests take the session-scoped `arch` fixture, so pytest runs every cpu test before every
Vulkan test and Taichi is initialised once per backend: simulations of the same structure then
share compiled kernels across test modules (sim/step/workspace.py). Vulkan runs on Debian's software Vulkan (lavapipe)
where there is no GPU; set SHATTERBOX_REQUIRE_VULKAN=1 (CI does) to fail rather than skip when
it is missing.
"""
import functools
import os
import sys
from pathlib import Path

import pytest

# software Vulkan (lavapipe) on one thread per test process: the suite already runs a process per
# core, and the physics tests' small scenes step twice as fast without lavapipe's thread handoffs
# (two elements: 3.0 against 6.0 ms per 10-step frame)
os.environ.setdefault("LP_NUM_THREADS", "1")
# ... and Taichi on one thread per test process: the threaded frame loop spins at its barriers,
# and two processes' spinning threads on two cores would wait a scheduler slice at each barrier
# (tests/test_skipping.py runs the threaded loop on its own, in a subprocess); a suite run with
# Taichi's parallel loops on two threads per process (and the frame loop on one) took 394 s
# against 360 s
if int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1")) > 1:
    os.environ.setdefault("SHATTERBOX_CPU_THREADS", "1")

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
# ... and CPU kernels compiled without Taichi's advanced optimisations (sim/runtime.py): a clean
# checkout's suite compiles the step kernels of ~36 structures (the test processes and the CLI
# subprocesses alike), and took 372 s against 592 s with them (428 s with only the CFG optimisation
# off). test_engine.py steps the optimised kernels once against these
from sim.runtime import QUICK_COMPILE_ENV  # noqa: E402
os.environ.setdefault(QUICK_COMPILE_ENV, "1")
# ... and the bond loop one bond at a time: on one thread the frame loop would otherwise compile
# the 8-lane bond loop (sim.step.bond_lanes), whose kernels take longer to compile; every run on
# two or more cores uses the scalar loop, so that is the path the suite exercises, and the lanes
# have tests of their own that ask for them (test_bond_lanes.py, test_skipping.py). A cold-cache
# run of test_cli.py and test_engine.py took 106 s against 140 s with the lanes (2026-12-25)
os.environ.setdefault("SHATTERBOX_BOND_LANES", "0")

SCENES = Path(__file__).resolve().parent / "scenes"


def vulkan_probe(attempts: int = 3) -> tuple[bool, str]:
    """Whether Taichi starts on Vulkan, tried in a subprocess (a broken driver may crash it).

    Tried up to `attempts` times: one CI run saw the probe fail in one test process while the
    Vulkan tests of the other passed on the same machine; the reason (exit code, the end of what
    it printed) is kept for the failure message. The probe runs in the repository, not wherever a
    test left the working directory.
    """
    import subprocess
    code = "import taichi as ti; ti.init(arch=ti.vulkan, log_level=ti.ERROR, offline_cache_max_size_of_files=1 << 30); import sys; " \
           "sys.exit(0 if ti.lang.impl.current_cfg().arch == ti.vulkan else 3)"
    reason = ""
    for attempt in range(attempts):
        try:
            run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                                 timeout=120, cwd=ROOT)
        except (OSError, subprocess.TimeoutExpired) as error:
            reason = f"attempt {attempt + 1}: {error!r}"
            continue
        if run.returncode == 0:
            return True, ""
        reason = f"attempt {attempt + 1}: exit code {run.returncode}; " + (run.stdout + run.stderr)[-800:]
    return False, reason


_VULKAN = None


@pytest.fixture(scope="session", params=["cpu", "vulkan"])
def arch(request):
    """Backend for physics tests: cpu (the scene's precision) and vulkan (f32)."""
    global _VULKAN
    if request.param == "vulkan":
        if _VULKAN is None:
            _VULKAN = vulkan_probe()
        if not _VULKAN[0]:
            if os.environ.get("SHATTERBOX_REQUIRE_VULKAN") == "1":
                pytest.fail("Taichi's Vulkan backend is not available (install mesa-vulkan-drivers "
                            f"libvulkan1); the probe said: {_VULKAN[1]}")
            pytest.skip("Taichi's Vulkan backend is not available here")
    return request.param


# Tests of logic that is the same kernel code on every backend (breaking criteria, debris, the
# firing API) run on cpu only, to keep the suite's time down; the dynamics (free fall, oscillation,
# contacts, conservation, rendering) run on both backends.
cpu_only = pytest.mark.parametrize("arch", ["cpu"], indirect=True)


@functools.lru_cache(maxsize=None)
def _offscreen():
    from app.render.viewers import offscreen_available
    return offscreen_available()


def require_offscreen():
    """Skip (or, with SHATTERBOX_REQUIRE_VULKAN=1, fail) when GGUI cannot render offscreen."""
    ok, reason = _offscreen()
    if not ok:
        if os.environ.get("SHATTERBOX_REQUIRE_VULKAN") == "1":
            pytest.fail(f"GGUI offscreen rendering is not available: {reason}")
        pytest.skip(reason)


def precision_for(arch: str) -> str:
    """f64 on cpu for tight analytic checks; Vulkan (software) runs f32."""
    return "f64" if arch == "cpu" else "f32"


def tol(arch: str, tight: float, loose: float) -> float:
    return tight if precision_for(arch) == "f64" else loose


@pytest.hookimpl(trylast=True)
def pytest_collection_modifyitems(items):
    """Run the tests in three blocks: those on the scenes' own backend and precision (cpu, mostly
    f32), then the `arch` = cpu ones (f64), then the Vulkan ones. Each switch re-initialises Taichi,
    which drops every compiled kernel; within a block, simulations of one structure share them."""
    def block(item):
        arch = getattr(item, "callspec", None) and item.callspec.params.get("arch")
        return {None: 0, "cpu": 1, "vulkan": 2}[arch]
    items.sort(key=block)  # stable: file order within a block
