"""Baking a run's frames into files other tools read: glTF 2.0 (.glb, .gltf) and USD (.usd, .usdc,
.usda); frames.py gathers them, gltf.py and usd.py write, check.py validates, read.py reads back."""
from __future__ import annotations

import time
from pathlib import Path

from sim.scene import SceneError

EXPORT_KINDS = {".glb": "gltf", ".gltf": "gltf", ".usd": "usd", ".usdc": "usd", ".usda": "usd"}


def export_kind(path, flag: str = "--out") -> str:
    """'gltf' | 'usd' for an export path; SceneError (exit 2) naming the flag for another extension."""
    kind = EXPORT_KINDS.get(Path(path).suffix.lower())
    if kind is None:
        raise SceneError(f"{str(path)!r}: unknown export type {Path(path).suffix or '(no extension)'!r}; use "
                         f"{', '.join(EXPORT_KINDS)}", flag)
    return kind


def companions(path: Path) -> list:
    """Files an export writes beside its path (a .gltf's buffer NAME.bin)."""
    return [path.with_suffix(".bin")] if path.suffix.lower() == ".gltf" else []


def write_export(data, path) -> float:
    """Write ExportData to path in the format its extension names; returns the seconds it took."""
    t0 = time.perf_counter()
    if export_kind(path) == "gltf":
        from app.export.gltf import write_gltf
        write_gltf(data, path)
    else:
        from app.export.usd import write_usd
        write_usd(data, path)
    return time.perf_counter() - t0


def write_exports(log, sim, paths, snap=None) -> dict:
    """Finish a FrameLog and write it to every path: {path: seconds}; the data is gathered once
    (snap: the caller's `sim.snapshot()` of now, if it has one)."""
    if not paths:
        return {}
    data = log.finish(sim, snap)
    return {str(p): write_export(data, p) for p in paths}
