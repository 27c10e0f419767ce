"""`shatterbox run`: headless simulation with a progress bar, writing summary, state, trajectory.

Outputs are written even when the run is interrupted (Ctrl-C) or fails part-way: they then hold
the frames done so far, and the summary says `"completed": false`. An output file that already
exists is kept: the new one gets the next free name (`out-2.npz`, app/commands/outputs.py) unless
`--overwrite` is given.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

from sim.measure.io import TrajectoryRecorder, save_state, save_summary, summary_json
from sim.scene import SceneError
from sim.scene.file import load_scene

from app.commands.outputs import check_file, claim


def apply_cli_overrides(args) -> list[str]:
    """Flags become --set overrides (so they get the scene file's checks); explicit --set wins."""
    overrides = []
    if getattr(args, "map", None):
        import json
        from pathlib import Path
        # a JSON string is a TOML basic string: quotes and backslashes in the path stay the path's
        overrides += [f"fracture.map={json.dumps(Path(args.map).resolve().as_posix())}", 'fracture.strategy="hierarchical"']
    overrides += list(args.overrides)
    if args.arch:
        overrides.append(f'sim.arch="{args.arch}"')
    if args.precision:
        overrides.append(f'sim.precision="{args.precision}"')
    return overrides


SLOW_BUILD_S = 10.0  # builds longer than this report their phases on stderr


def build_simulation(scene, with_cells: bool = False):
    """Build the model and its Simulation (warning on stderr about elements that did not fit):
    (model, sim, build seconds). Shared by run and record."""
    from sim.build.model import build_model
    from sim.simulation import Simulation

    t0 = time.perf_counter()
    model = build_model(scene, with_cells=with_cells)
    if model.packing and model.packing.removed:
        print(f"shatterbox: warning: only {model.n_elements} of {model.packing.requested} elements fit "
              f"without overlap", file=sys.stderr)
    sim = Simulation(model)  # refuses a time step above the stability bound (SceneError: exit 2)
    build_s = time.perf_counter() - t0
    for warning in sim.warnings:
        print(f"shatterbox: warning: {warning}", file=sys.stderr)
    if build_s > SLOW_BUILD_S:  # a big wall: say where the wait went
        parts = ", ".join(f"{name} {seconds:.1f} s" for name, seconds in sim.build_phases_s.items() if seconds >= 0.1)
        print(f"shatterbox: {model.n_elements} elements, {model.n_bonds} bonds ready in {build_s:.1f} s ({parts})",
              file=sys.stderr)
    return model, sim, build_s


def simulate_frames(sim, frames: int, bar, after_frame=None, then: str = "; writing what was done"):
    """Step `frames` frames, health-checked, calling after_frame() after each and ticking the
    progress bar: (completed, exit code). Ctrl-C (130) or an error (1) stops it with a message
    (ending in `then`), so the caller still writes what was done."""
    try:
        for _ in range(frames):
            sim.step_frame()
            sim.check_health()
            if after_frame is not None:
                after_frame()
            bar.update(1)
        return True, 0
    except KeyboardInterrupt:
        print(f"\nshatterbox: interrupted after {sim.frames_done} frames{then}", file=sys.stderr)
        return False, 130
    except Exception as exc:  # keep what was simulated
        print(f"\nshatterbox: error after {sim.frames_done} frames: {exc}{then}", file=sys.stderr)
        return False, 1


def run_scene(args) -> int:
    from tqdm import tqdm

    scene = load_scene(args.scene, apply_cli_overrides(args))
    frames = scene.sim.frames if args.frames is None else args.frames
    if frames < 0:
        raise SceneError(f"{frames} is out of range: must be >= 0", "--frames")
    outputs = claim_outputs(args)
    model, sim, build_s = build_simulation(scene, with_cells=False)
    # spooled beside the output, so a big wall's frames stream to that disk, not to memory
    recorder = None
    if outputs.get("trajectory"):
        Path(outputs["trajectory"]).parent.mkdir(parents=True, exist_ok=True)
        recorder = TrajectoryRecorder(Path(outputs["trajectory"]).parent)
        recorder.add(sim.state.to_numpy())
    bar = tqdm(total=frames, unit="frame", disable=args.quiet or None, file=sys.stderr,
               desc=f"{scene.name} ({model.n_elements} elements, {sim.arch})")
    with bar:
        completed, code = simulate_frames(sim, frames, bar, None if recorder is None else
                                          lambda: recorder.add(sim.state.to_numpy()))
    snap = sim.snapshot()
    summary = sim.summary(snap)
    summary.update(completed=completed, build_time_s=build_s, scene_file=str(args.scene))
    if "summary" in outputs:
        save_summary(outputs["summary"], summary)
    else:
        print(summary_json(summary), file=getattr(args, "stdout", sys.stdout))
    if "state" in outputs:
        save_state(outputs["state"], model, snap, sim.initial_pos)
    if recorder is not None:
        recorder.save(outputs["trajectory"], model, snap)
    return code


def claim_outputs(args, names=("summary", "state", "trajectory")) -> dict:
    """{name: the path to write} for the files of those flags asked for: each its own
    path, or (an earlier file there, no --overwrite) the next free numbered name, said on stdout
    (on stderr when stdout carries the summary JSON)."""
    note = getattr(args, "stdout", sys.stdout) if args.summary else sys.stderr
    outputs = {name: claim(getattr(args, name), getattr(args, "overwrite", False), note)
               for name in names if getattr(args, name)}
    for name, path in outputs.items():  # now, not after a long run: a bad path is bad input (exit 2)
        check_file(path, f"--{name}")
    return outputs
