"""Choosing the Taichi backend. Entry points call `init_taichi`; nothing initialises at import."""
from __future__ import annotations

import os

import taichi as ti

ARCHES = {"cpu": "cpu", "gpu": "gpu", "cuda": "cuda", "vulkan": "vulkan", "metal": "metal"}
PRECISIONS = {"f32": ti.f32, "f64": ti.f64}
# Taichi's compiled-kernel cache on disk: kernels are compiled per structure (element count, bond
# capacity, switches: sim/step/workspace.py), and Taichi's default 100 MB held few of them: at 101 MB
# its least-recently-used cleaning had dropped a 10^5 wall built the session before, whose first
# step then compiled again (19 s of compiling on a 2-core machine). Every Taichi process cleans the
# shared cache to its own limit when it ends, so the few that call ti.init themselves (the test
# suite's Vulkan probe, the offscreen probe, the export viewer) pass the same 1 << 30: with the
# default, each test run trimmed the cache back to ~100 MB
OFFLINE_CACHE_BYTES = 1 << 30
# SHATTERBOX_QUICK_COMPILE=1 compiles CPU kernels without Taichi's advanced optimisations (its
# whole-kernel CFG passes, store-to-load forwarding above all, took most of a cold compile; LLVM still
# optimises): the default scene's first frame with an empty cache took 8.5-9.0 s against 23.1-23.4 s
# (4 s of compiling against 18.5 s, nearly all the step kernel's), and its steps were 9-15 % slower
# (2026-12-18, 2-core machine; CFG optimisation alone off: 13.3 s, steps 2-4 % slower). A clean
# checkout's test suite compiles the step kernels of ~36 structures, so it sets this
# (tests/conftest.py); a user's runs keep the optimised kernels. Vulkan keeps the optimisations:
# with the CFG pass off there, the suite's Vulkan tests read slower (slower shaders on software
# Vulkan), and with all of them off 81.5 s against 88.0 s, one run each: no clear gain
QUICK_COMPILE_ENV = "SHATTERBOX_QUICK_COMPILE"


def current_arch() -> str | None:
    """Name of the backend Taichi is running on, or None before initialisation."""
    prog = ti.lang.impl.get_runtime().prog
    if prog is None:
        return None
    return ti.lang.impl.current_cfg().arch.name


# Walls from this many elements are built and solved on the CPU kernels (sim/build/*_kernels.py,
# sim/step/equilibrium_kernels.py). Every process compiles each kernel again from the cache's LLVM
# IR: ~1.7 s for the static solve's, where a 10^4 wall's whole solve takes 0.7-1.2 s, and they save
# seconds only from ~10^5 elements on (2026-12-17)
CPU_KERNELS_MIN_ELEMENTS = 20_000


def cpu_kernels_for(n_elements: int) -> bool:
    """Whether a model of `n_elements` is built and solved on the CPU kernels: Taichi runs on a
    CPU and the wall is big enough to repay their compilation."""
    return runs_on_cpu() and n_elements >= CPU_KERNELS_MIN_ELEMENTS


def runs_on_cpu() -> bool:
    """Whether Taichi is running, on a CPU: where the build's and the static solve's kernels run on
    numpy arrays in place (on a GPU each call would copy them to the device)."""
    return current_arch() in ("x64", "arm64")


def init_taichi(arch: str = "cpu", precision: str = "f32", *, force: bool = False) -> str:
    """Initialise Taichi for `arch` and `precision` unless it already runs that way.

    Re-initialising invalidates every existing field, so a process keeps one backend and one
    precision; simulations sharing them can coexist. Returns the backend actually used
    ('gpu' resolves to cuda/vulkan/metal, or falls back to cpu when there is no GPU).
    """
    if arch not in ARCHES:
        raise ValueError(f"arch {arch!r} is not one of {', '.join(ARCHES)}")
    if precision not in PRECISIONS:
        raise ValueError(f"precision {precision!r} is not one of {', '.join(PRECISIONS)}")
    fp = PRECISIONS[precision]
    running = current_arch()
    same_fp = running is not None and ti.lang.impl.get_runtime().default_fp == fp
    if not force and same_fp and (arch == "gpu" and running != "x64" or running == _taichi_name(arch)):
        return running
    # SHATTERBOX_CPU_THREADS: for running several simulations side by side; otherwise the cores
    # this process may use (Taichi counts the machine's, which a container's quota may not give)
    options = {"cpu_max_num_threads": env_threads("SHATTERBOX_CPU_THREADS") or usable_cpu_count()}
    if arch == "cpu" and os.environ.get(QUICK_COMPILE_ENV, "").strip() == "1":
        options["advanced_optimization"] = False
    if arch != "cpu":  # before Taichi creates its Vulkan instance (a GPU backend may be Vulkan)
        from sim.vulkan_layer import enable
        enable(warn=arch == "vulkan")
    ti.init(arch=getattr(ti, ARCHES[arch]), default_fp=fp, default_ip=ti.i32, random_seed=0,
            offline_cache=True, offline_cache_max_size_of_files=OFFLINE_CACHE_BYTES, log_level=ti.WARN, **options)
    return current_arch()


def _taichi_name(arch: str) -> str:
    return {"cpu": "x64", "cuda": "cuda", "vulkan": "vulkan", "metal": "metal"}.get(arch, arch)


def usable_cpu_count() -> int:
    """Cores this process may run on: its CPU affinity, capped by a cgroup v2 CPU quota."""
    try:
        cores = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        cores = os.cpu_count() or 1
    try:
        quota, period = open("/sys/fs/cgroup/cpu.max").read().split()[:2]
        if quota != "max":
            cores = min(cores, max(1, -(-int(quota) // int(period))))
    except (OSError, ValueError):
        pass
    return max(1, cores)


def env_threads(name: str) -> int | None:
    """A thread count from environment variable `name` (None when unset or empty)."""
    value = os.environ.get(name, "").strip()
    if not value:
        return None
    if not value.isdigit() or int(value) < 1:
        from sim.scene.spec import SceneError  # the CLI's clear one-line error, exit code 2
        raise SceneError(f"{value!r} is not a whole number of threads >= 1", "environment", name)
    return int(value)
