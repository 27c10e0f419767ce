"""A small Vulkan layer that lets Taichi free its descriptor sets on software Vulkan.

Taichi 1.7 frees descriptor sets only a whole pool at a time and opens a new pool only when one
refuses an allocation; lavapipe never refuses, so every kernel launch's sets stay alive for the
life of the process (on Mesa 25 a long `--arch vulkan` run dies at the kernel's limit of memory
mappings). `pool_limit.c` makes pools refuse past their `maxSets`, as the Vulkan spec allows.

`enable()` compiles the layer once into the user's cache (it needs a C compiler and the Vulkan
headers: Debian's `gcc` and `libvulkan-dev`) and names it in the environment the Vulkan loader
reads when Taichi or GGUI create their Vulkan instance, so call it before either does
(`sim.runtime.init_taichi` and the app's viewers do). Without a compiler it changes nothing.
SHATTERBOX_VULKAN_LAYER=0 leaves the loader's layers alone.
"""
from __future__ import annotations

import ctypes
import hashlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
import warnings
from pathlib import Path

LAYER_NAME = "VK_LAYER_SHATTERBOX_pool_limit"
SOURCE = Path(__file__).with_name("pool_limit.c")
SWITCH_ENV = "SHATTERBOX_VULKAN_LAYER"
_LIBRARY = "libshatterbox_pool_limit.so"
_built: dict[str, Path | None] = {}  # this process's answer, by source digest: the build runs once


def cache_dir() -> Path:
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    digest = hashlib.sha256(SOURCE.read_bytes()).hexdigest()[:16]
    return base / "shatterbox" / "vulkan_layer" / digest


def _compiler() -> str | None:
    return os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")


def build() -> Path | None:
    """The layer's folder (library and manifest), compiled if it is not in the cache yet; None
    where it cannot be built here (not Linux, no compiler, no Vulkan headers)."""
    folder = cache_dir()
    key = str(folder)
    if key in _built:
        return _built[key]
    library = folder / _LIBRARY
    if not library.exists():
        compiler = _compiler()
        if not sys.platform.startswith("linux") or compiler is None:
            _built[key] = None
            return None
        folder.mkdir(parents=True, exist_ok=True)
        # compiled beside its final name and renamed into place: test workers build it at once
        with tempfile.NamedTemporaryFile(dir=folder, suffix=".so", delete=False) as tmp:
            partial = Path(tmp.name)
        try:
            run = subprocess.run([compiler, "-O2", "-shared", "-fPIC", "-fvisibility=hidden", "-o", str(partial),
                                  str(SOURCE), "-lpthread"], capture_output=True, text=True, timeout=120)
        except (OSError, subprocess.TimeoutExpired):
            run = None
        if run is None or run.returncode != 0:
            partial.unlink(missing_ok=True)
            _built[key] = None
            return None
        os.replace(partial, library)
    manifest = folder / "pool_limit.json"
    if not manifest.exists():
        text = json.dumps({"file_format_version": "1.1.2", "layer": {
            "name": LAYER_NAME, "type": "GLOBAL", "library_path": f"./{_LIBRARY}", "api_version": "1.3.0",
            "implementation_version": "1", "description": "descriptor pools that refuse sets past their maxSets"}})
        partial = manifest.with_suffix(f".{os.getpid()}.tmp")
        partial.write_text(text)
        os.replace(partial, manifest)
    _built[key] = folder
    return folder


def _prepend(var: str, value: str, sep: str = os.pathsep):
    parts = [p for p in os.environ.get(var, "").split(sep) if p]
    if value not in parts:
        os.environ[var] = sep.join([value] + parts)


def enable(*, warn: bool = False) -> bool:
    """Build the layer if needed and enable it for the Vulkan instances this process creates from
    now on. Returns whether it is enabled; `warn` says why not (for runs on Taichi's Vulkan backend,
    where it matters)."""
    if os.environ.get(SWITCH_ENV, "").strip() == "0":
        return False
    folder = build()
    if folder is None:
        if warn:
            warnings.warn("could not build sim/vulkan_layer (needs a C compiler and the Vulkan headers: Debian "
                          "`gcc libvulkan-dev`): on software Vulkan (lavapipe) Taichi's kernel launches then keep "
                          "memory they never give back, and on Mesa 25 a long run crashes", RuntimeWarning, stacklevel=2)
        return False
    _prepend("VK_ADD_LAYER_PATH", str(folder))   # added to the loader's search (VK_LAYER_PATH would replace it)
    _prepend("VK_INSTANCE_LAYERS", LAYER_NAME, ":")
    return True


def stats() -> dict | None:
    """What the layer holds in this process: descriptor pools alive, sets alive in them, and the
    allocations it refused (each one a caller moving to a new pool); None if it is not built."""
    folder = build()
    if folder is None:
        return None
    lib = ctypes.CDLL(str(folder / _LIBRARY))  # the loader's copy: dlopen of one path is one library
    pools, sets, refused = ctypes.c_uint64(), ctypes.c_uint64(), ctypes.c_uint64()
    lib.shatterbox_pool_limit_stats(ctypes.byref(pools), ctypes.byref(sets), ctypes.byref(refused))
    return {"pools_alive": pools.value, "sets_alive": sets.value, "refused": refused.value}
