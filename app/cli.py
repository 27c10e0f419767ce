"""`shatterbox` command line: one entry point, one subcommand per way in.

    shatterbox run SCENE.toml [--frames N] [--arch cpu|gpu|cuda|vulkan] [--precision f32|f64]
                   [--set key=value ...] [--summary out.json] [--state out.npz] [--trajectory traj.npz]

Exit codes: 0 success, 2 bad input (scene file, flags), 1 a failure during the run, 130 Ctrl-C.
"""
from __future__ import annotations

import argparse
import os
import sys

from sim.scene import SceneError


def _add_scene_args(p: argparse.ArgumentParser):
    p.add_argument("scene", help="TOML scene file (see docs/scenes.md), e.g. scenes/default.toml")
    p.add_argument("--frames", type=int, default=None, metavar="N",
                   help="frames to simulate (default: the scene's sim.frames)")
    p.add_argument("--arch", choices=["cpu", "gpu", "cuda", "vulkan", "metal"], default=None,
                   help="Taichi backend (default: the scene's sim.arch, normally cpu)")
    p.add_argument("--precision", choices=["f32", "f64"], default=None,
                   help="floating-point precision (default: the scene's sim.precision)")
    p.add_argument("--map", metavar="IMG", default=None,
                   help="brittleness map image (black = hard, white = brittle) for the wall's front face; "
                        "implies --set fracture.strategy=hierarchical unless --set says otherwise")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", dest="overrides",
                   help="override a scene value, e.g. --set material.bond_break_strain=0.02 "
                        "--set shots[0].velocity_m_s=[0,0,-20]; repeatable")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="shatterbox",
        description="Shatterbox: controllable fracture of bonded-sphere walls (EDEM) in Taichi.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    run = sub.add_parser("run", help="simulate a scene headless (no rendering) and write summary/state/trajectory",
                         description="Simulate a scene without any rendering, with a progress bar.")
    _add_scene_args(run)
    run.add_argument("--summary", metavar="OUT.json", help="write the run summary as JSON (default: print it)")
    run.add_argument("--state", metavar="OUT.npz", help="write the final state (elements, bonds, fragments)")
    run.add_argument("--trajectory", metavar="TRAJ.npz",
                     help="write positions and orientations of every element and ball at every frame")
    run.set_defaults(handler=_cmd_run)
    return parser


def _cmd_run(args) -> int:
    from app.run import run_scene
    return run_scene(args)


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    # Taichi prints banners to stdout (on import and on every ti.init); send everything to stderr
    # and keep the real stdout for the command's own output, so `shatterbox run S > out.json` is JSON
    sys.stdout.flush()
    args.stdout = os.fdopen(os.dup(1), "w")
    os.dup2(2, 1)
    try:
        return args.handler(args)
    except SceneError as exc:
        print(f"shatterbox: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("shatterbox: interrupted", file=sys.stderr)
        return 130
    finally:
        sys.stdout.flush()
        args.stdout.flush()
        os.dup2(args.stdout.fileno(), 1)


if __name__ == "__main__":
    sys.exit(main())
