"""Writing what a run produced: final state and per-frame trajectory (numpy .npz), summary JSON.

Every file is written to a temporary file beside it and moved into place, so a crash or Ctrl-C never
leaves half a file; the .npz files are byte for byte the same for the same arrays (no time stamps
in them), so two runs of a scene can be compared by their bytes.
"""
from __future__ import annotations

import json
import math
import os
import tempfile
import zipfile
from pathlib import Path

import numpy as np

_ZIP_EPOCH = (1980, 1, 1, 0, 0, 0)  # the earliest time a zip entry can carry: a fixed stamp


def write_atomically(path, write) -> Path:
    """Call write(binary file) on a temporary file beside `path`, then move it into place."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            os.fchmod(f.fileno(), 0o644)  # mkstemp makes 0600; an output should read like any file
            write(f)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise
    return path


def save_npz(path, arrays: dict) -> Path:
    """np.savez_compressed's format (np.load reads it), without the zip entries' time stamps."""
    def write(f):
        with zipfile.ZipFile(f, "w", compression=zipfile.ZIP_DEFLATED) as archive:
            for name, value in arrays.items():
                entry = zipfile.ZipInfo(f"{name}.npy", date_time=_ZIP_EPOCH)
                entry.compress_type = zipfile.ZIP_DEFLATED
                with archive.open(entry, "w", force_zip64=True) as member:
                    np.lib.format.write_array(member, np.asanyarray(value), allow_pickle=False)
    return write_atomically(path, write)


class TrajectoryRecorder:
    """Collects element and ball poses once per frame; `save` writes them to one .npz."""

    def __init__(self):
        self.frames = {"time_s": [], "elem_pos": [], "elem_quat": [], "ball_pos": [], "ball_quat": [], "ball_active": []}

    def add(self, snap: dict):
        for key in self.frames:
            value = snap[key]
            self.frames[key].append(np.float32(value) if key == "time_s" else
                                    value.astype(np.float32) if value.dtype.kind == "f" else value.copy())

    def __len__(self):
        return len(self.frames["time_s"])

    def save(self, path, model, snap: dict):
        arrays = {k: np.stack(v) for k, v in self.frames.items()}
        save_npz(path, dict(arrays, ball_radius=snap["ball_radius"].astype(np.float32),
                            elem_radius=np.float32(model.elem_radius), bond_pairs=model.bond_pairs.astype(np.int32)))


def save_state(path, model, snap: dict, initial_pos=None):
    """Final state; `elem_pos0` is the state at t = 0 (after settling), `elem_pos_packed` the packing."""
    keys = ["elem_pos", "elem_vel", "elem_quat", "elem_omega", "bond_pairs", "bond_intact", "bond_level",
            "bond_strength", "bond_broken_by", "bond_broken_time", "fragment_id", "ball_pos", "ball_vel",
            "ball_active", "ball_radius"]
    save_npz(path, dict(elem_pos0=model.elem_pos0 if initial_pos is None else initial_pos,
                        elem_pos_packed=model.elem_pos0, elem_mass=model.elem_mass,
                        elem_radius=np.float64(model.elem_radius), time_s=np.float64(snap["time_s"]),
                        **{k: snap[k] for k in keys}))


def _json_safe(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None  # JSON has no inf/nan
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    if isinstance(value, np.generic):
        return _json_safe(value.item())
    return value


def summary_json(summary: dict) -> str:
    return json.dumps(_json_safe(summary), indent=2)


def save_summary(path, summary: dict):
    text = (summary_json(summary) + "\n").encode("utf-8")
    write_atomically(path, lambda f: f.write(text))
