"""The LAMMPS peer scene (bench/peer/) for the engine, and LAMMPS itself, run side by side.

    python bench/peer.py [--steps 20000] [--repeats 2] [--no-lammps]

The engine runs the same centres (`bench/peer/wall_xyz.txt`, explicit elements, numbered in Morton
order as LAMMPS sorts its atoms), the same bonds (every pair closer than 2.6 r), the same stiffness
(2e7 N/m for bonds and contacts), ball and time step (5e-6 s), with its own defaults for everything
the two codes model differently (damping, breaking criteria; LAMMPS holds the bottom row fixed, the
engine lets the floor carry it).
Particle-steps per second = 2049 (the wall and the ball) x steps / stepping time, as the LAMMPS
harness counts them from its "Loop time". LAMMPS runs with 2 MPI ranks, one thread each.
"""
from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

PEER = ROOT / "bench" / "peer"
RADIUS_M, BOND_CUT_RADII = 0.017, 2.6
DT_S, STEPS = 5e-6, 20_000
BODIES = 2049  # the harness's particle count: wall and ball


def peer_scene(steps: int = STEPS, step_loop: str = "auto"):
    """The peer's wall as an engine scene (explicit elements and bonds)."""
    from scipy.spatial import cKDTree
    from sim import scene_from_dict
    from sim.build.packing import spatial_order
    # the same centres in Morton order, as the engine numbers the walls it packs (and as LAMMPS
    # sorts its atoms spatially by default, atom_modify sort): neighbours close in memory
    pos = np.loadtxt(PEER / "wall_xyz.txt")
    pos = pos[spatial_order(pos, 2.0 * RADIUS_M)]
    pairs = sorted(cKDTree(pos).query_pairs(BOND_CUT_RADII * RADIUS_M))
    frame_steps = 2000  # 100 frames per simulated second at dt = 5e-6 s
    return scene_from_dict({
        "name": "lammps_peer",
        "elements": {"positions_m": pos.tolist(), "radius_m": RADIUS_M},
        "bonds": {"pairs": [list(p) for p in pairs]},
        "material": {"density_kg_m3": 2500.0, "bond_stiffness_n_m": 2.0e7, "contact_stiffness_n_m": 2.0e7},
        "floor": {"height_m": -RADIUS_M},
        "sim": {"dt_s": DT_S, "frame_rate_hz": 1.0 / (DT_S * frame_steps), "frames": max(1, steps // frame_steps),
                "allow_unstable_dt": True, "step_loop": step_loop},
        "shots": [{"time_s": 0.0, "position_m": [0.5, 0.5, 0.21], "velocity_m_s": [0.0, 0.0, -8.0],
                   "radius_m": 0.15, "density_kg_m3": 2500.0}],
    }, "bench/peer/lammps_peer")


def run_engine(steps: int = STEPS, arch: str = "cpu", step_loop: str = "auto") -> dict:
    from sim.simulation import Simulation
    sim = Simulation.from_scene(peer_scene(steps, step_loop), arch=arch)
    sim.step(20)  # compile and warm up
    t0 = time.perf_counter()
    sim.step(steps)
    wall = time.perf_counter() - t0
    s = sim.summary()
    threads = s["frame_loop_threads"]
    loop = f"{s['step_loop']} loop" + (f", {threads} threads" if s["step_loop"] == "serial" else "")
    return {"code": f"shatterbox ({loop}, {sim.arch})", "steps": steps, "stepping_s": wall,
            "particle_steps_per_s": BODIES * steps / wall, "bonds": s["bonds"], "bonds_intact": s["bonds"] - s["bonds_broken"],
            "stable_dt_estimate_s": s["stable_dt_estimate_s"]}


def lammps_binary() -> Path | None:
    venv = Path(os.environ.get("PEER_VENV", Path.home() / ".cache" / "peer-venv"))
    lmp = venv / "lib" / "python3.11" / "site-packages" / "lammps" / "lmp"
    return lmp if lmp.exists() and (venv / "bin" / "mpirun").exists() else None


def run_lammps(steps: int = STEPS, ranks: int = 2) -> dict | None:
    lmp = lammps_binary()
    if lmp is None:
        return None
    venv = lmp.parents[4]
    with tempfile.TemporaryDirectory() as tmp:
        shutil.copy(PEER / "wall.data", tmp)
        env = dict(os.environ, LD_LIBRARY_PATH=str(venv / "lib"), OMP_NUM_THREADS="1")
        subprocess.run([str(venv / "bin" / "mpirun"), "-np", str(ranks), str(lmp), "-in", str(PEER / "in.wall_bpm"),
                        "-var", "nsteps", str(steps), "-var", "dumpfinal", "0", "-log", "log.lammps", "-screen", "none"],
                       cwd=tmp, env=env, check=True)
        log = (Path(tmp) / "log.lammps").read_text()
    loop = float(re.search(r"^Loop time of ([0-9.eE+-]+)", log, re.M).group(1))
    intact = re.search(r"^RESULT bonds_intact (\S+)", log, re.M)
    return {"code": f"LAMMPS BPM ({ranks} MPI ranks)", "steps": steps, "stepping_s": loop,
            "particle_steps_per_s": BODIES * steps / loop, "bonds_intact": float(intact.group(1)) if intact else None}


def side_by_side(steps: int = STEPS, repeats: int = 2, lammps: bool = True) -> dict:
    """Best of `repeats` of each, interleaved (LAMMPS, engine, LAMMPS, engine, ...)."""
    best = {}
    for _ in range(repeats):
        runs = [run_lammps(steps)] if lammps else []
        runs.append(run_engine(steps))
        for r in runs:
            if r is not None and (r["code"] not in best or r["stepping_s"] < best[r["code"]]["stepping_s"]):
                best[r["code"]] = r
            if r is not None:
                print(f"  {r['code']:32s} {r['particle_steps_per_s']:.3g} particle-steps/s ({r['stepping_s']:.2f} s)", flush=True)
    rows = list(best.values())
    peer = next((r for r in rows if r["code"].startswith("LAMMPS")), None)
    for r in rows:
        r["x_lammps"] = r["particle_steps_per_s"] / peer["particle_steps_per_s"] if peer else None
    return {"steps": steps, "dt_s": DT_S, "repeats": repeats, "rows": rows}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=STEPS)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--no-lammps", action="store_true", help="the engine only")
    args = ap.parse_args(argv)
    out = side_by_side(args.steps, args.repeats, not args.no_lammps)
    for r in out["rows"]:
        ratio = "" if r["x_lammps"] is None else f"  {r['x_lammps']:.2f} x LAMMPS"
        print(f"{r['code']:32s} {r['particle_steps_per_s']:.3g} particle-steps/s{ratio}")


if __name__ == "__main__":
    main()
