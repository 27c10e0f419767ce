"""Writing what a run produced: final state and per-frame trajectory (numpy .npz), summary JSON.

An output never replaces an earlier one by accident: `free_path` finds the next free numbered
name (`default-2.mp4`). Every file is written to a temporary file beside it and moved into place,
so a crash or Ctrl-C never leaves half a file; the .npz files are byte for byte the same for the
same arrays (no time stamps in them), so two runs of a scene can be compared by their bytes.
"""
from __future__ import annotations

import itertools
import json
import math
import os
import tempfile
import zipfile
from pathlib import Path
from typing import Callable, Iterable

import numpy as np

_ZIP_EPOCH = (1980, 1, 1, 0, 0, 0)  # the earliest time a zip entry can carry: a fixed stamp


def taken(path: Path) -> bool:
    """Something an earlier run wrote is there: a file, or a folder with anything in it."""
    if path.is_dir():
        return any(path.iterdir())
    return path.exists() or path.is_symlink()


def numbered(path: Path, number: int) -> Path:
    """'recordings/default.mp4', 2 -> 'recordings/default-2.mp4' (a folder: 'frames' -> 'frames-2')."""
    return path.with_name(f"{path.stem}-{number}{path.suffix}")


def free_path(path: Path, companions: Callable[[Path], Iterable[Path]] = lambda p: ()) -> Path:
    """`path`, or the first numbered variant for which neither it nor its companions are taken."""
    for candidate in itertools.chain([path], (numbered(path, n) for n in itertools.count(2))):
        if not any(taken(p) for p in (candidate, *companions(candidate))):
            return candidate
    raise AssertionError("unreachable")  # itertools.count never ends


def write_atomically(path, write) -> Path:
    """Call write(binary file) on a temporary file beside `path`, then move it into place."""
    def write_file(tmp):
        with open(tmp, "wb") as f:
            write(f)
    return write_path_atomically(path, write_file)


def write_path_atomically(path, write, suffix: str = ".tmp") -> Path:
    """Call write(temporary path) for a file beside `path` (named to end in `suffix`, for writers
    that choose the format by extension), then move it into place; on any failure it is removed."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=suffix)
    os.close(fd)
    try:
        write(tmp)
        os.chmod(tmp, 0o644)  # mkstemp makes 0600; an output should read like any file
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
                with _member(archive, name) as member:
                    np.lib.format.write_array(member, np.asanyarray(value), allow_pickle=False)
    return write_atomically(path, write)


class TrajectoryRecorder:
    """Element and ball poses once per frame, streamed to spool files as they come (memory stays
    flat in the number of frames: a 10^5-element wall is 2.8 MB a frame); `save` writes them as one
    .npz of stacked arrays, (frames, ...) per key, copying each spool into its member in chunks."""

    KEYS = ("time_s", "elem_pos", "elem_quat", "ball_pos", "ball_quat", "ball_active")

    def __init__(self, spool_dir=None):
        self._dir = tempfile.TemporaryDirectory(prefix=".trajectory-", dir=spool_dir)
        self._files = {key: open(os.path.join(self._dir.name, key), "wb") for key in self.KEYS}
        self._frame = {}  # key -> (dtype, per-frame shape), from the first frame
        self._count = 0

    def add(self, snap: dict):
        for key in self.KEYS:
            value = np.asarray(snap[key])
            value = value.astype(np.float32) if value.dtype.kind == "f" else value
            if key not in self._frame:
                self._frame[key] = (value.dtype, value.shape)
            elif (value.dtype, value.shape) != self._frame[key]:
                raise ValueError(f"trajectory frame {self._count}: {key} changed from {self._frame[key]} to "
                                 f"{(value.dtype, value.shape)}")
            self._files[key].write(np.ascontiguousarray(value).tobytes())
        self._count += 1

    def __len__(self):
        return self._count

    def save(self, path, model, snap: dict):
        extra = {"ball_radius": snap["ball_radius"].astype(np.float32), "elem_radius": np.float32(model.elem_radius),
                 "bond_pairs": model.bond_pairs.astype(np.int32)}
        for f in self._files.values():
            f.flush()

        def write(f):
            with zipfile.ZipFile(f, "w", compression=zipfile.ZIP_DEFLATED) as archive:
                for key in self.KEYS:
                    dtype, shape = self._frame.get(key, (np.dtype(np.float32), ()))
                    with _member(archive, key) as member:
                        np.lib.format.write_array_header_2_0(member, {
                            "descr": np.lib.format.dtype_to_descr(dtype), "fortran_order": False,
                            "shape": (self._count,) + tuple(shape)})
                        with open(self._files[key].name, "rb") as spool:
                            while chunk := spool.read(1 << 24):
                                member.write(chunk)
                for key, value in extra.items():
                    with _member(archive, key) as member:
                        np.lib.format.write_array(member, np.asanyarray(value), allow_pickle=False)
        written = write_atomically(path, write)
        self.close()
        return written

    def close(self):
        """Remove the spool files (done by `save`, and when the recorder is collected)."""
        for f in self._files.values():
            f.close()
        self._dir.cleanup()


def _member(archive, name):
    """A deflated .npy member without a time stamp (same bytes for the same arrays)."""
    entry = zipfile.ZipInfo(f"{name}.npy", date_time=_ZIP_EPOCH)
    entry.compress_type = zipfile.ZIP_DEFLATED
    return archive.open(entry, "w", force_zip64=True)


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
