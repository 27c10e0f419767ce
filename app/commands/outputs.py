"""Output names that never replace what an earlier run wrote.

`run` and `record` write to the path asked for when nothing is there; when a file (or a non-empty
PNG folder) is, they write to the first free `NAME-2.EXT`, `NAME-3.EXT`, ... instead and say so;
`--overwrite` replaces the old output. A recording's summary JSON goes beside its video, so a name
is free only when the video and its summary both are.
"""
from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Callable, Iterable

from sim.measure.io import free_path, numbered, taken  # noqa: F401  (the numbering lives with the writers)
from sim.scene import SceneError


def claim(path, overwrite: bool, note=None, companions: Callable[[Path], Iterable[Path]] = lambda p: ()) -> Path:
    """Where to write what was asked for at `path`: itself with `overwrite` or when free, else the
    next free numbered name, announced on `note` (a text stream; default stderr)."""
    path = Path(path)
    if overwrite:
        return path
    free = free_path(path, companions)
    if free != path:
        print(f"shatterbox: {path} exists; writing {free} instead (--overwrite replaces it)",
              file=note or sys.stderr, flush=True)
    return free


def check_folder(folder: Path, flag: str):
    """Make the output folder now (before any simulating) or refuse the flag that named it (exit 2)."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise SceneError(f"cannot create the output folder {str(folder)!r}: {exc.strerror or exc}", flag) from None
    if not folder.is_dir() or not os.access(folder, os.W_OK | os.X_OK):
        raise SceneError(f"the output folder {str(folder)!r} is not writable", flag)


def check_file(path: Path, flag: str):
    """An output file's folder is made and writable, and the path itself is not a folder."""
    check_folder(path.parent, flag)
    if path.is_dir():
        raise SceneError(f"{str(path)!r} is a folder; give a file name", flag)
