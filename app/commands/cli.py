"""`shatterbox` command line: one entry point, one subcommand per way in.

    shatterbox run SCENE.toml [--frames N] [--arch ARCH] [--precision f32|f64] [--map IMG]
                   [--set key=value ...] [--summary out.json] [--state out.npz] [--trajectory traj.npz] [--overwrite]
    shatterbox record SCENE.toml [--frames N | --seconds S] [--fps F] [--size WxH] [--out OUT.mp4|.gif|DIR/]
                   [--color-mode MODE] [--camera-position X,Y,Z] [--camera-lookat X,Y,Z] [--fov DEG]
                   [--debris|--no-debris] [--arch ...] [--precision ...] [--map IMG] [--set ...] [--overwrite]
    shatterbox export SCENE.toml [--out NAME.glb|.gltf|.usd|.usdc|.usda ...] [--color-mode MODE]
                   [--debris|--no-debris] [run's --frames, --arch, --precision, --map, --set, --summary,
                   --trajectory, --overwrite]
    shatterbox batch BATCH.toml [--jobs N] [--out DIR] [--quiet] [--overwrite] [--executor local|ray]
                   [--address ADDR]
    shatterbox app [SCENE.toml] [--map IMG] [--size WxH] [--paused] [--out-dir DIR] [--maps-dir DIR] [--export glb|usd]
                   [--status-file JSON] [--arch ...] [--precision ...] [--set ...]

ARCH is a Taichi backend of `sim.arch` (cpu, gpu, ...; `shatterbox run --help` lists them); MODE a
colour mode of `app.render.colours.COLOR_MODES`. `app` opens the interactive sandbox window
(`shatterbox app --help` lists its keys).

Exit codes: 0 success, 2 bad input (scene file, flags), 1 a failure during the run, 130 Ctrl-C.
No command replaces an existing output file unless given --overwrite (app/commands/outputs.py).
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import signal
import sys
import threading

from sim.scene import SceneError, SimSpec


def _sim_choices(name: str) -> tuple:
    return next(f.metadata["choices"] for f in dataclasses.fields(SimSpec) if f.name == name)


# the scene's own lists (SimSpec validates sim.arch and sim.precision against them): one list each
ARCH_CHOICES = _sim_choices("arch")
PRECISION_CHOICES = _sim_choices("precision")


def _add_backend_args(p: argparse.ArgumentParser):
    """--arch, --precision, --map and --set: what every command that builds a simulation takes."""
    p.add_argument("--arch", choices=ARCH_CHOICES, default=None,
                   help="Taichi backend (default: the scene's sim.arch, normally cpu)")
    p.add_argument("--precision", choices=PRECISION_CHOICES, default=None,
                   help="floating-point precision (default: the scene's sim.precision)")
    p.add_argument("--map", metavar="IMG", default=None,
                   help="brittleness map image (black = hard, white = brittle) for the wall's front face; "
                        "implies --set fracture.strategy=hierarchical unless --set says otherwise")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", dest="overrides",
                   help="override a scene value, e.g. --set material.bond_break_strain=0.02 "
                        "--set shots[0].velocity_m_s=[0,0,-20]; repeatable")


def _add_scene_args(p: argparse.ArgumentParser):
    p.add_argument("scene", help="TOML scene file (see docs/scenes.md), e.g. scenes/default.toml")
    p.add_argument("--frames", type=int, default=None, metavar="N",
                   help="frames to simulate (default: the scene's sim.frames)")
    _add_backend_args(p)
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _add_overwrite_arg(p: argparse.ArgumentParser, what: str):
    p.add_argument("--overwrite", action="store_true",
                   help=f"replace {what} (default: keep it and write to the next free name, NAME-2.EXT, "
                        f"saying so)")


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
    _add_overwrite_arg(run, "an existing --summary, --state or --trajectory file")
    run.set_defaults(handler=_cmd_run)

    from app.commands.record import COLOR_MODES, parse_size, positive_float, vec3
    rec = sub.add_parser("record", help="simulate a scene and render every frame offscreen into MP4, GIF or PNG frames",
                         description="Simulate a scene and render each simulated frame offscreen (GGUI, software "
                                     "Vulkan works) into a video: one video frame per simulated frame of 1/FPS s. "
                                     "The run summary (plus video_* keys) is written beside it.")
    _add_scene_args(rec)
    rec.add_argument("--seconds", type=positive_float, default=None, metavar="S",
                     help="simulated (and video) seconds to record: round(S * fps) frames; not with --frames")
    rec.add_argument("--fps", type=positive_float, default=None, metavar="F",
                     help="video frame rate, and simulated frames per second: overrides sim.frame_rate_hz "
                          "(default: the scene's sim.frame_rate_hz)")
    rec.add_argument("--size", type=parse_size, default=(1280, 720), metavar="WxH",
                     help="frame size in pixels, both even (default: 1280x720)")
    rec.add_argument("--out", metavar="PATH", default=None,
                     help="output: .mp4 (H.264), .gif, or a folder of PNG frames (no extension, or a trailing '/'); "
                          "default: recordings/<scene name>.mp4")
    rec.add_argument("--color-mode", choices=COLOR_MODES, default="material",
                     help="element colours: material (stone), map (the brittleness map on the wall), fragment, "
                          "level (bond hierarchy level), strength (p_i) (default: material)")
    rec.add_argument("--camera-position", type=vec3, default=None, metavar="X,Y,Z",
                     help="camera position in m (sets camera.framing=manual; default: the scene's [camera], "
                          "auto framing of the wall)")
    rec.add_argument("--camera-lookat", type=vec3, default=None, metavar="X,Y,Z",
                     help="point the camera looks at, in m (sets camera.framing=manual)")
    rec.add_argument("--fov", type=positive_float, default=None, metavar="DEG",
                     help="vertical field of view in degrees (camera.fov_deg)")
    rec.add_argument("--debris", action=argparse.BooleanOptionalAction, default=None,
                     help="fine debris on or off (debris.enabled; default: the scene's)")
    rec.add_argument("--export", action="append", default=[], metavar="NAME.glb|.usd",
                     help="also bake the recorded frames into this glTF (.glb, .gltf) or USD (.usd, .usdc, .usda) "
                          "file, as `shatterbox export` does; repeatable")
    _add_overwrite_arg(rec, "an existing video (or non-empty PNG folder), its summary and --export files")
    rec.set_defaults(handler=_cmd_record)

    exp = sub.add_parser("export", help="simulate a scene and bake its frames into glTF (.glb/.gltf) or USD "
                                        "(.usd/.usdc/.usda) for Blender, Houdini, game engines",
                         description="Simulate a scene headless and write its frames as glTF 2.0 and/or USD: one "
                                     "mesh per Voronoi cell, one animated node per element (frame k at k / fps s), "
                                     "the balls, optional debris; fragment id, bond level and break time per "
                                     "element; every colour mode (docs/export.md).")
    _add_scene_args(exp)
    exp.add_argument("--out", action="append", default=None, metavar="NAME.glb|.gltf|.usd|.usdc|.usda",
                     help="file to write, by its extension: .glb (binary glTF), .gltf (+ NAME.bin), .usd/.usdc "
                          "(binary USD), .usda (text USD); repeatable, every file gets the same frames "
                          "(default: recordings/<scene name>.glb)")
    exp.add_argument("--color-mode", choices=COLOR_MODES, default="material",
                     help="the colour mode shown by default; all of them are in the file (default: material)")
    exp.add_argument("--debris", action=argparse.BooleanOptionalAction, default=None,
                     help="fine debris on or off (debris.enabled; default: the scene's), exported as instanced chips")
    exp.add_argument("--summary", metavar="OUT.json", help="write the run summary as JSON (default: print it)")
    exp.add_argument("--trajectory", metavar="TRAJ.npz", help="also write the frames as `run --trajectory` does")
    _add_overwrite_arg(exp, "an existing --out, --summary or --trajectory file")
    exp.set_defaults(handler=_cmd_export)

    from app.commands.batch import EXECUTORS, positive_int
    bat = sub.add_parser("batch", help="record many runs (scenes, maps, parameter sweeps) from a batch file, "
                                       "with a contact sheet and a summary table",
                         description="Record every run of a TOML batch file (see docs/batch.md), each in its own "
                                     "process, then write <out>/contact_sheet.png (the final frames in a grid) and "
                                     "<out>/summary.csv and summary.json (one row per run). Exit code 1 when a run "
                                     "failed; the others still run.")
    bat.add_argument("batch", help="TOML batch file, e.g. scenes/batch_maps.toml")
    bat.add_argument("--jobs", type=positive_int, default=1, metavar="N",
                     help="runs at once (default: 1); each gets cpu_count // N CPU threads")
    bat.add_argument("--out", metavar="DIR", default=None,
                     help="output folder (default: the batch file's out, else recordings/<batch name>/)")
    bat.add_argument("--quiet", action="store_true", help="no progress bar")
    bat.add_argument("--overwrite", action="store_true",
                     help="re-record every run, replacing what an earlier batch left in the output folder "
                          "(default: keep the runs it finished with the same settings, record the others)")
    bat.add_argument("--executor", choices=EXECUTORS, default="local",
                     help="where the runs execute: local (child processes of this one, the default) or ray "
                          "(Ray tasks: a local Ray sized by --jobs, or the cluster --address names; needs "
                          "pip install 'shatterbox[cluster]')")
    bat.add_argument("--address", metavar="ADDR", default=None,
                     help="with --executor ray, join this running Ray cluster (auto, HOST:PORT or "
                          "ray://HOST:10001) instead of starting a local Ray; see docs/batch.md")
    bat.set_defaults(handler=_cmd_batch)

    from app.sandbox.actions import help_text
    ap = sub.add_parser("app", help="the interactive sandbox: paint a brittleness map, regroup, fire balls, record",
                        description="Open the interactive sandbox window (Taichi GGUI; needs a display and "
                                    "Vulkan, software Vulkan works). Press H in the window for this list of keys.",
                        epilog="keys and mouse in the window:\n" + help_text(),
                        formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scene", nargs="?", default=None, help="TOML scene file (default: scenes/default.toml)")
    _add_backend_args(ap)
    ap.add_argument("--size", type=parse_size, default=(1280, 720), metavar="WxH", help="window size (default 1280x720)")
    ap.add_argument("--out-dir", default="recordings", metavar="DIR",
                    help="where recordings, screenshots and saved maps go (default: recordings/)")
    ap.add_argument("--maps-dir", default="maps", metavar="DIR", help="maps offered on keys 1-9 (default: maps/)")
    ap.add_argument("--paused", action="store_true", help="start paused")
    ap.add_argument("--export", action="append", default=[], choices=("glb", "gltf", "usd", "usdc", "usda"),
                    help="each recording (R) also bakes its frames into this kind of file beside the video "
                         "(as `shatterbox export`; written when the recording stops); repeatable")
    ap.add_argument("--status-file", metavar="JSON", default=None,
                    help="keep writing the on-screen status (and checksums) to this JSON file (for scripts)")
    ap.set_defaults(handler=_cmd_app)
    return parser


def _cmd_app(args) -> int:
    from app.commands.app import app_command
    return app_command(args)


def _cmd_run(args) -> int:
    from app.commands.run import run_scene
    return run_scene(args)


def _cmd_export(args) -> int:
    from app.commands.export import export_scene
    return export_scene(args)


def _cmd_record(args) -> int:
    from app.commands.record import record_scene
    return record_scene(args)


def _cmd_batch(args) -> int:
    from app.commands.batch import batch_command
    return batch_command(args)


def _take_ctrl_c():
    """Make SIGINT raise KeyboardInterrupt even when it came in ignored: a non-interactive shell
    starts `cmd &` with SIGINT ignored, and Python keeps that, so a background batch (or a batch's
    own runs, which it stops with SIGINT) would otherwise run on and lose the promise that an
    interrupt still leaves a playable video, a summary and the table."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.default_int_handler)


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    _take_ctrl_c()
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
