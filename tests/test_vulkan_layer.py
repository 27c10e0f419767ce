"""sim/vulkan_layer: Taichi's descriptor pools are released on software Vulkan.

Without the layer, lavapipe never refuses a descriptor set, Taichi keeps one pool for the whole
process and every kernel launch's sets stay in it (on Mesa 25 a long run segfaults at the kernel's
limit of memory mappings). With it, pools refuse past their maxSets, Taichi opens new ones and frees
the old: few pools and sets stay alive however many launches run.
"""
import json
import os
from pathlib import Path

import pytest
from conftest import vulkan_probe

from bench.vulkan_pool_layer import run_case
from sim import vulkan_layer

LAUNCHES = 5000


def _require(condition: bool, reason: str):
    if not condition:
        if os.environ.get("SHATTERBOX_REQUIRE_VULKAN") == "1":
            pytest.fail(reason)
        pytest.skip(reason)


@pytest.mark.vulkan
def test_taichi_moves_to_new_descriptor_pools_and_frees_the_old():
    _require(vulkan_layer.build() is not None, "no C compiler or Vulkan headers (Debian: gcc libvulkan-dev)")
    available, reason = vulkan_probe()
    _require(available, f"Taichi's Vulkan backend is not available: {reason}")
    case = run_case(layer=True, launches=LAUNCHES)  # a kernel of two loops, a sync every 200 launches
    assert case["exit_code"] == 0, case.get("error")
    held = case["layer_stats"]
    sets = 2 * LAUNCHES  # a descriptor set per task
    # Taichi's pools take 64 sets: it was refused once per pool filled, and the full ones are gone
    assert held["refused"] >= sets // 64 - 1
    assert held["pools_alive"] <= 3
    assert held["sets_alive"] <= 3 * 64
    assert case["mappings_end"] - case["mappings_warm"] < 100  # without it on Mesa 25: 2 a launch, 8,000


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
