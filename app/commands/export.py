"""`shatterbox export`: simulate a scene headless and bake its frames into glTF and/or USD files.

    shatterbox export scenes/default.toml --out recordings/default.glb --out recordings/default.usd

Takes `run`'s flags (--frames, --map, --set, --arch, --precision, --summary, --trajectory). Every
`--out` gets the same frames: frame 0 is the wall before the first step, frame k is k / fps s
later (the scene's `sim.frame_rate_hz`). The colour modes all go into each file (glTF material
variants, a USD variant set); `--color-mode` picks the one shown by default. Debris go in as
instanced chips when the scene has them on (`--debris`/`--no-debris`). Interrupted (Ctrl-C) or
failed part-way, the files are still written with the frames done, and the summary says
`"completed": false`. An existing file is kept (the next free name is used) unless `--overwrite`.
"""
from __future__ import annotations

import sys
from pathlib import Path

from sim.measure.io import TrajectoryRecorder, save_summary, summary_json
from sim.scene import SceneError
from sim.scene.file import load_scene

from app.commands.outputs import check_file, claim
from app.commands.record import view_overrides
from app.commands.run import apply_cli_overrides, build_simulation, claim_outputs, simulate_frames
from app.export import companions, export_kind, write_exports


def claim_exports(paths, overwrite: bool, note) -> list:
    """The export paths to write (checked now: exit 2 before any simulating), each its own or the
    next free name; two --out naming one file is refused."""
    out = []
    for given in paths:
        export_kind(given)
        path = claim(Path(given), overwrite, note, companions=companions)
        if path in out:
            raise SceneError(f"{given!r} is given twice", "--out")
        check_file(path, "--out")
        out.append(path)
    return out


def export_scene(args) -> int:
    from tqdm import tqdm

    from app.export.frames import FrameLog

    scene = load_scene(args.scene, view_overrides(args) + apply_cli_overrides(args))
    frames = scene.sim.frames if args.frames is None else args.frames
    if frames < 0:
        raise SceneError(f"{frames} is out of range: must be >= 0", "--frames")
    stdout = getattr(args, "stdout", sys.stdout)
    note = stdout if args.summary else sys.stderr
    overwrite = getattr(args, "overwrite", False)
    paths = claim_exports(args.out or [Path("recordings") / f"{scene.name}.glb"], overwrite, note)
    outputs = claim_outputs(args, ("summary", "trajectory"))
    summary_path, trajectory_path = outputs.get("summary"), outputs.get("trajectory")

    model, sim, build_s = build_simulation(scene, with_cells=True)  # the cells are the exported meshes
    log = FrameLog(sim, color_mode=args.color_mode)
    recorder = TrajectoryRecorder(trajectory_path.parent) if trajectory_path else None

    def add_frame():
        log.add(sim)
        if recorder is not None:
            recorder.add(sim.state.to_numpy())
    add_frame()
    bar = tqdm(total=frames, unit="frame", disable=args.quiet or None, file=sys.stderr,
               desc=f"{scene.name} ({model.n_elements} elements, {sim.arch})")
    with bar:  # interrupted or failed, the files below are still written with the frames done
        completed, code = simulate_frames(sim, frames, bar, add_frame, then="; exporting what was done")
    snap = sim.snapshot()
    seconds = write_exports(log, sim, paths, snap)
    for path, s in seconds.items():
        print(f"shatterbox: wrote {path} ({len(log)} frames, {s:.2f} s)", file=sys.stderr)
    summary = sim.summary(snap)
    summary.update(completed=completed, build_time_s=build_s, scene_file=str(args.scene), export_paths=list(seconds),
                   export_frames=len(log), export_time_s=seconds, export_color_mode=args.color_mode,
                   export_debris=log.with_debris)
    if summary_path:
        save_summary(summary_path, summary)
    else:
        print(summary_json(summary), file=stdout)
    if recorder is not None:
        recorder.save(trajectory_path, model, snap)
    return code
