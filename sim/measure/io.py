"""Writing what a run produced: final state and per-frame trajectory (numpy .npz), summary JSON."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np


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
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        arrays = {k: np.stack(v) for k, v in self.frames.items()}
        np.savez_compressed(path, **arrays, ball_radius=snap["ball_radius"].astype(np.float32),
                            elem_radius=np.float32(model.elem_radius), bond_pairs=model.bond_pairs.astype(np.int32))


def save_state(path, model, snap: dict, initial_pos=None):
    """Final state; `elem_pos0` is the state at t = 0 (after settling), `elem_pos_packed` the packing."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    keys = ["elem_pos", "elem_vel", "elem_quat", "elem_omega", "bond_pairs", "bond_intact", "bond_level",
            "bond_strength", "bond_broken_by", "bond_broken_time", "fragment_id", "ball_pos", "ball_vel",
            "ball_active", "ball_radius"]
    np.savez_compressed(path, elem_pos0=model.elem_pos0 if initial_pos is None else initial_pos,
                        elem_pos_packed=model.elem_pos0, elem_mass=model.elem_mass,
                        elem_radius=np.float64(model.elem_radius), time_s=np.float64(snap["time_s"]),
                        **{k: snap[k] for k in keys})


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
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(summary_json(summary) + "\n", encoding="utf-8")
