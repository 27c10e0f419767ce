"""Export: how long baking a scene into each format takes, how big the files are, and what the
formats' own validators say. Writes bench/results/export.json.

    python bench/export.py [--scene scenes/default.toml] [--frames N]

One simulation (cells built, the scene's debris), its frames gathered once (`FrameLog`), then each
writer timed on the same data: .glb, .gltf (+ .bin), .usd (crate), .usda (text). The validators
(Khronos glTF-Validator on node, usd-core's UsdValidation) are timed too, but are not part of an export.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.results_io import save_results, stamped  # noqa: E402

FORMATS = ("glb", "gltf", "usd", "usda")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scene", default=str(ROOT / "scenes" / "default.toml"))
    p.add_argument("--frames", type=int, default=None, help="default: the scene's sim.frames")
    args = p.parse_args(argv)

    from app.export import companions, write_export
    from app.export.check import check, gltf_validator_available
    from app.export.frames import FrameLog
    from sim import Simulation, load_scene

    scene = load_scene(args.scene)
    frames = scene.sim.frames if args.frames is None else args.frames
    t0 = time.perf_counter()
    sim = Simulation.from_scene(scene, arch="cpu", with_cells=True)
    build_s = time.perf_counter() - t0
    log = FrameLog(sim)
    log.add(sim)
    t0 = time.perf_counter()
    for _ in range(frames):
        sim.step_frame()
        log.add(sim)
    simulate_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    data = log.finish(sim)
    gather_s = time.perf_counter() - t0
    rows = []
    with tempfile.TemporaryDirectory() as folder:
        for fmt in FORMATS:
            path = Path(folder) / f"{scene.name}.{fmt}"
            write_s = write_export(data, path)
            size = path.stat().st_size + sum(c.stat().st_size for c in companions(path) if c.exists())
            row = {"format": fmt, "write_s": write_s, "bytes": size}
            if fmt in ("usd", "usda") or gltf_validator_available():
                t0 = time.perf_counter()
                errors, warnings, _ = check(path)
                row.update(validator_errors=errors, validator_warnings=warnings, validate_s=time.perf_counter() - t0)
            rows.append(row)
            print(f"{fmt:5s} write {write_s:6.2f} s  {size / 1e6:7.1f} MB  "
                  f"validator: {row.get('validator_errors', '-')} errors, {row.get('validator_warnings', '-')} warnings")
    d = data.debris
    result = stamped(scene=scene.name, elements=data.n_elements, frames=data.n_frames,
                     debris_pieces=0 if d is None else int(d.owner.size), build_with_cells_s=build_s,
                     simulate_s=simulate_s, gather_s=gather_s, formats=rows)
    print(f"wrote {save_results('export', result)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
