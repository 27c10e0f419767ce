"""The static equilibrium's multigrid options on a big wall: setup, CG solve, iterations and the
solution's difference from the chosen options', for pyamg's defaults and a few variants.
Writes bench/results/equilibrium_solver.json.

    python bench/equilibrium_solver.py [--elements 100000]

The wall is bench/big_wall.py's (the paper's radius, depth and density); K and the load are
built once (sim/step/equilibrium.py), then each variant makes its hierarchy and solves to 1e-10.
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.results_io import RESULTS, stamped, write_results  # noqa: E402

SYMMETRIC_GS = ("block_gauss_seidel", {"sweep": "symmetric"})


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--elements", type=int, default=100000)
    p.add_argument("--out", default=str(RESULTS / "equilibrium_solver.json"))
    args = p.parse_args(argv)
    import pyamg

    from sim import Scene, WallSpec
    from sim.build.blas import one_blas_thread
    from sim.build.model import build_model
    from sim.step.equilibrium import AMG_OPTIONS, coarse_options, scaled_system

    side = math.sqrt(args.elements / 2048.0)
    model = build_model(Scene(wall=WallSpec(size_m=(side, side, 0.08), elements=args.elements)), with_cells=False)
    n = model.n_elements
    K, scale, b, B = scaled_system(model, model.scene.sim.gravity_m_s2)
    coarse = coarse_options(n)
    variants = {
        "chosen (AMG_OPTIONS)": dict(coarse, **AMG_OPTIONS),
        "pyamg defaults (smoothed, improved candidates, symmetric GS)": dict(coarse),
        "unsmoothed, symmetric GS": dict(coarse, smooth=None, improve_candidates=None),
        "smoothed, forward/backward GS": dict(coarse, improve_candidates=None, presmoother=AMG_OPTIONS["presmoother"],
                                              postsmoother=AMG_OPTIONS["postsmoother"]),
    }
    rows, reference = [], None
    for name, options in variants.items():
        with one_blas_thread():
            t0 = time.perf_counter()
            ml = pyamg.smoothed_aggregation_solver(K, B=B, **options)
            t1 = time.perf_counter()
            residuals = []
            q = ml.solve(b, tol=1e-10, accel="cg", maxiter=2000, residuals=residuals)
            t2 = time.perf_counter()
        u = (q * scale).reshape(n, 6)[:, :3]
        reference = u if reference is None else reference
        rows.append({"variant": name, "setup_s": t1 - t0, "solve_s": t2 - t1, "total_s": t2 - t0,
                     "iterations": len(residuals) - 1, "levels": len(ml.levels), "coarse_unknowns": ml.levels[-1].A.shape[0],
                     "relative_residual": float(np.linalg.norm(b - K @ q) / np.linalg.norm(b)),
                     "max_difference_from_chosen": float(np.abs(u - reference).max() / np.abs(reference).max())})
        print(f"{name:60s} setup {t1 - t0:5.1f} s  solve {t2 - t1:5.1f} s  {len(residuals) - 1:3d} iterations", flush=True)
    write_results(args.out, stamped(elements=n, bonds=model.n_bonds, variants=rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
