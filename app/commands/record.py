"""`shatterbox record`: simulate a scene and render every simulated frame offscreen into a video.

One video frame per simulated frame: `--fps F` sets both the video frame rate and the simulated
time per frame (it overrides `sim.frame_rate_hz`), so the video plays in real time at exactly F
frames/s however slow rendering is. The model is built with Voronoi cells and drawn by
`app.render.viewers.OffscreenViewer` (GGUI, hidden window; software Vulkan works).

The output kind follows `--out`: `.mp4` (H.264 through imageio-ffmpeg; width and height must be
even), `.gif` (Pillow; identical consecutive frames are merged into one longer frame by the GIF
encoder, so a still scene can give fewer GIF frames, with the same total duration), or a folder of
PNG frames when the path has no extension or ends with '/'. The summary JSON of `shatterbox run`,
plus the `video_*` keys, goes beside the video (`<out stem>.json`, or `summary.json` in a PNG folder).

An interrupted recording (Ctrl-C, or an error while simulating or rendering) still closes the
writer, so the file plays with the frames done, and writes the summary with `"completed": false`.
An earlier recording is never replaced: when the video or its summary exists (a PNG folder: is not
empty), the next free name is used (`default-2.mp4` and `default-2.json`) and said on stdout;
`--overwrite` replaces it.

`--export NAME.glb|.usd` (repeatable) also bakes the simulated frames into glTF / USD files, as
`shatterbox export` does (app/export/): the video's frames plus frame 0, the wall before the first step.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

from sim.measure.io import save_summary
from sim.scene import SceneError
from sim.scene.file import load_scene

from app.commands.outputs import check_folder, claim
from app.commands.run import apply_cli_overrides, build_simulation, simulate_frames
from app.render.video import FrameWriter
from app.render.colours import COLOR_MODES  # noqa: F401  (Taichi-free: the CLI and the batch command take it from here)

VIDEO_KINDS = {".mp4": "mp4", ".gif": "gif"}


def parse_size(text: str) -> tuple[int, int]:
    """'WxH' -> (W, H), both positive and even (H.264 with 4:2:0 chroma needs even sizes); an
    argparse type, so bad values exit 2 with a message naming --size."""
    parts = text.lower().replace(" ", "").split("x")
    try:
        w, h = (int(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not WIDTHxHEIGHT in pixels, e.g. 1280x720") from None
    if w <= 0 or h <= 0:
        raise argparse.ArgumentTypeError(f"{text!r}: width and height must be positive")
    if w % 2 or h % 2:
        raise argparse.ArgumentTypeError(f"{text!r}: width and height must be even (H.264 video needs even sizes), "
                                         f"e.g. {w + w % 2}x{h + h % 2}")
    if w > 8192 or h > 8192:
        raise argparse.ArgumentTypeError(f"{text!r}: at most 8192 pixels a side")
    return w, h


def positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"{text!r} must be > 0")
    return value


def vec3(text: str) -> tuple[float, float, float]:
    """'x,y,z' -> three finite floats (an argparse type)."""
    try:
        values = tuple(float(p) for p in text.replace(" ", "").strip("[]()").split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not three numbers X,Y,Z") from None
    if len(values) != 3 or not all(np.isfinite(values)):
        raise argparse.ArgumentTypeError(f"{text!r} is not three finite numbers X,Y,Z")
    return values


def view_overrides(args) -> list[str]:
    """The camera and debris flags as --set overrides (so they get the scene file's checks)."""
    out = []
    for flag, key in (("camera_position", "position_m"), ("camera_lookat", "lookat_m")):
        value = getattr(args, flag, None)
        if value is not None:
            out += ['camera.framing="manual"', f"camera.{key}=[{', '.join(map(repr, value))}]"]
    if getattr(args, "fov", None) is not None:
        out.append(f"camera.fov_deg={float(args.fov)!r}")
    if getattr(args, "debris", None) is not None:
        out.append(f"debris.enabled={'true' if args.debris else 'false'}")
    return out


def record_overrides(args) -> list[str]:
    """Every scene override `record` applies for its flags, in order (explicit --set wins over the
    view flags; --fps sets the simulated frame rate). `shatterbox batch` checks runs with it."""
    overrides = view_overrides(args) + apply_cli_overrides(args)
    if getattr(args, "fps", None) is not None:
        overrides.append(f"sim.frame_rate_hz={float(args.fps)!r}")
    return overrides


def output_kind(out: str) -> tuple[str, Path]:
    """('mp4' | 'gif' | 'png', path) for an --out value; SceneError (exit 2) for other extensions."""
    path = Path(out)
    if out.endswith(("/", os.sep)) or not path.suffix:
        return "png", path
    kind = VIDEO_KINDS.get(path.suffix.lower())
    if kind is None:
        raise SceneError(f"{out!r}: unknown video type {path.suffix!r}; use .mp4, .gif, or a folder (no extension "
                         f"or a trailing '/') for PNG frames", "--out")
    return kind, path


def summary_path(kind: str, path: Path) -> Path:
    return path / "summary.json" if kind == "png" else path.with_suffix(".json")


def _check_writable(kind: str, path: Path):
    check_folder(path if kind == "png" else path.parent, "--out")
    if kind != "png" and path.is_dir():
        raise SceneError(f"{str(path)!r} is a folder; give a file name or end it with '/' for PNG frames", "--out")


def _camera_summary(camera):
    if camera is None:
        return None
    return {"position_m": list(camera.position), "lookat_m": list(camera.lookat), "up": list(camera.up),
            "fov_deg": camera.fov_deg}


def record_scene(args, on_frame=None, viewer=None) -> int:
    """Run the `record` command for parsed arguments (see app/commands/cli.py); returns the exit code.

    on_frame(count, image): called after each frame is written (count = frames written so far); an
    exception it raises (KeyboardInterrupt included) interrupts the recording like Ctrl-C or a
    render error would. viewer: an object with the `app.render.viewers` Viewer interface to draw with
    instead of a new `OffscreenViewer` (it is closed at the end).
    """
    from tqdm import tqdm

    if args.frames is not None and args.seconds is not None:
        raise SceneError("give --frames or --seconds, not both", "--seconds")
    kind, out = output_kind(args.out) if args.out else (None, None)
    scene = load_scene(args.scene, record_overrides(args))
    fps = float(scene.sim.frame_rate_hz)
    if args.seconds is not None:
        frames = int(round(args.seconds * fps))
    else:
        frames = scene.sim.frames if args.frames is None else args.frames
    if frames < 0:
        raise SceneError(f"{frames} is out of range: must be >= 0", "--frames")
    if out is None:
        kind, out = "mp4", Path("recordings") / f"{scene.name}.mp4"
    out = claim(out, getattr(args, "overwrite", False), getattr(args, "stdout", sys.stdout),
                companions=lambda candidate: [summary_path(kind, candidate)])
    _check_writable(kind, out)
    size = tuple(args.size)
    from app.commands.export import claim_exports
    exports = claim_exports(getattr(args, "export", None) or [], getattr(args, "overwrite", False),
                            getattr(args, "stdout", sys.stdout))

    model, sim, build_s = build_simulation(scene, with_cells=True)
    log = None
    if exports:  # the same frames into glTF / USD files (app/export): frame 0 is the wall before the first step
        from app.export.frames import FrameLog
        log = FrameLog(sim, color_mode=args.color_mode)
        log.add(sim)
    if viewer is None:
        from app.render.viewers import OffscreenViewer
        viewer = OffscreenViewer(size=size, color_mode=args.color_mode)
    writer = None
    timing = {"render_s": 0.0, "encode_s": 0.0, "first_render_s": None}
    completed, code = False, 0
    bar = tqdm(total=frames, unit="frame", disable=args.quiet or None, file=sys.stderr,
               desc=f"{scene.name} ({model.n_elements} elements, {sim.arch}) -> {out}")

    def render_frame():
        if log is not None:
            log.add(sim)
        t0 = time.perf_counter()
        viewer.begin()
        viewer.draw(sim)
        image = viewer.frame()
        t1 = time.perf_counter()
        writer.append(image)
        timing["render_s"] += t1 - t0
        if timing["first_render_s"] is None:  # opens the window and compiles the cell kernel
            timing["first_render_s"] = t1 - t0
        timing["encode_s"] += time.perf_counter() - t1
        if on_frame is not None:
            on_frame(writer.count, image)
    try:  # interrupted or failed, the writer is closed and the summary written below
        writer = FrameWriter(kind, out, fps)
        completed, code = simulate_frames(sim, frames, bar, render_frame, then="")
    except KeyboardInterrupt:
        print("\nshatterbox: interrupted before the first frame", file=sys.stderr)
        code = 130
    except Exception as exc:  # noqa: BLE001  (the writer could not open)
        print(f"\nshatterbox: error before the first frame: {exc}", file=sys.stderr)
        code = 1
    finally:
        bar.close()
        written = 0
        if writer is not None:
            try:
                writer.close()
            except Exception as exc:  # noqa: BLE001
                print(f"shatterbox: error closing {out}: {exc}", file=sys.stderr)
                code = code or 1
            written = writer.count
        try:
            viewer.close()
        except Exception:  # noqa: BLE001  (a viewer that failed to open may fail to close too)
            pass
    if not completed:
        if written:
            print(f"shatterbox: closed {out} with the {written} frames done (playable)", file=sys.stderr)
        else:
            print(f"shatterbox: no frames were written to {out}", file=sys.stderr)
    snap = sim.snapshot()
    export_s = {}
    if log is not None:
        from app.export import write_exports
        export_s = write_exports(log, sim, exports, snap)
    summary = sim.summary(snap)
    if exports:
        summary.update(export_paths=list(export_s), export_frames=len(log), export_time_s=export_s)
    summary.update(completed=completed, build_time_s=build_s, scene_file=str(args.scene),
                   video_path=str(out), video_kind=kind, video_frames=written, video_fps=fps,
                   video_size=list(size), color_mode=getattr(viewer, "color_mode", args.color_mode),
                   camera=_camera_summary(getattr(viewer, "camera", None)),
                   render_time_per_frame_s=timing["render_s"] / written if written else None,
                   render_time_first_frame_s=timing["first_render_s"],
                   encode_time_per_frame_s=timing["encode_s"] / written if written else None)
    spath = summary_path(kind, out)
    save_summary(spath, summary)
    if completed:
        print(f"shatterbox: wrote {out} ({written} frames, {size[0]}x{size[1]}, {fps:g} fps; "
              f"{summary['render_time_per_frame_s'] or 0:.3f} s render per frame) and {spath}"
              + "".join(f"; {p} ({s:.2f} s)" for p, s in export_s.items()), file=sys.stderr)
    return code
