"""sim/vulkan_layer: Taichi's descriptor pools are released on software Vulkan.

Without the layer, lavapipe never refuses a descriptor set, Taichi keeps one pool for the whole
process and every kernel launch's sets stay in it (on Mesa 25 a long run segfaults at the kernel's
limit of memory mappings). With it, pools refuse past their maxSets, Taichi opens new ones and frees
the old: few pools and sets stay alive however many launches run.
"""
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import vulkan_probe

from sim import vulkan_layer

ROOT = Path(__file__).resolve().parent.parent

LAUNCHES = 5000
SCRIPT = f"""
import json, sys
from sim.runtime import init_taichi
import taichi as ti
init_taichi("vulkan")
from sim.vulkan_layer import stats
a = ti.field(ti.f32, 1000)

@ti.kernel
def two_tasks():
    for i in a:
        a[i] += 1.0
    for i in a:
        a[i] *= 0.5

for _ in range({LAUNCHES}):
    two_tasks()
ti.sync()
print(json.dumps(stats()))
"""


def _require(condition: bool, reason: str):
    if not condition:
        if os.environ.get("SHATTERBOX_REQUIRE_VULKAN") == "1":
            pytest.fail(reason)
        pytest.skip(reason)


@pytest.mark.vulkan
def test_taichi_moves_to_new_descriptor_pools_and_frees_the_old(tmp_path):
    _require(vulkan_layer.build() is not None, "no C compiler or Vulkan headers (Debian: gcc libvulkan-dev)")
    available, reason = vulkan_probe()
    _require(available, f"Taichi's Vulkan backend is not available: {reason}")
    script = tmp_path / "launches.py"  # a file: Taichi reads a kernel's source
    script.write_text(SCRIPT)
    run = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300, cwd=ROOT,
                         env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert run.returncode == 0, run.stderr[-2000:]
    held = json.loads(run.stdout.strip().splitlines()[-1])
    sets = 2 * LAUNCHES  # a descriptor set per task
    # Taichi's pools take 64 sets: it was refused once per pool filled, and the full ones are gone
    assert held["refused"] >= sets // 64 - 1
    assert held["pools_alive"] <= 3
    assert held["sets_alive"] <= 3 * 64


def test_enable_names_the_layer_for_the_loader(monkeypatch):
    _require(vulkan_layer.build() is not None, "no C compiler or Vulkan headers (Debian: gcc libvulkan-dev)")
    monkeypatch.setenv("VK_INSTANCE_LAYERS", "VK_LAYER_KHRONOS_validation")
    monkeypatch.delenv("VK_ADD_LAYER_PATH", raising=False)
    monkeypatch.delenv(vulkan_layer.SWITCH_ENV, raising=False)
    assert vulkan_layer.enable()
    assert vulkan_layer.enable()  # twice: named once
    assert os.environ["VK_INSTANCE_LAYERS"] == f"{vulkan_layer.LAYER_NAME}:VK_LAYER_KHRONOS_validation"
    folder = Path(os.environ["VK_ADD_LAYER_PATH"])
    manifest = json.loads((folder / "pool_limit.json").read_text())
    assert manifest["layer"]["name"] == vulkan_layer.LAYER_NAME
    assert (folder / manifest["layer"]["library_path"]).is_file()
    monkeypatch.setenv(vulkan_layer.SWITCH_ENV, "0")
    monkeypatch.delenv("VK_INSTANCE_LAYERS")
    assert not vulkan_layer.enable()
    assert "VK_INSTANCE_LAYERS" not in os.environ
