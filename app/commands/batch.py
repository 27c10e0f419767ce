"""`shatterbox batch`: many `shatterbox record` runs from one TOML file, then one contact sheet of
their final frames and one table of their summaries.

A batch file (every key in docs/batch.md; paths are relative to the batch file):

    [batch]
    name = "maps"                    # default: the file's stem
    out = "../recordings/maps"       # default: recordings/<name>/ (from the working folder)
    frames = 45                      # record settings, the default of every run: frames or seconds,
    size = "320x240"                 #   fps, size, color_mode, format (mp4 | gif | png), arch, precision
    columns = 3                      # contact sheet columns (default: the last sweep key's values)

    [[runs]]
    scene = "star.toml"
    map = "../maps/star.png"         # optional, like --map
    set = {"wall.elements" = 800}    # --set overrides; or ["wall.elements=800", ...]
    sweep = {"fracture.n" = [0.001, 1, 30]}  # one run per combination (Cartesian product)

A run table may also give any record setting for itself, `name`, and sweep `scene`, `map`, a
record setting or any scene key. Expanded runs are named from what they sweep (`star_n=0.001`).
Everything is checked before anything runs, each run's scene with its overrides through
`sim.scene.file.load_scene`; a problem raises `SceneError` naming the batch file and the dotted
key, e.g. `runs[1].sweep.fracture.n` (the command line exits 2).

Each run is its own process, `python -m app record ARGS...` (exactly `shatterbox record`):
Taichi is initialised once per process, and a crash then ends only its own run. Its video's last
frame is then saved as `<run>.final.png`, for the contact sheet. `jobs` runs go at once, each
with SHATTERBOX_CPU_THREADS (and lavapipe's LP_NUM_THREADS) = cpu_count // jobs. A failed run is
reported with its log's tail, and the others go on. Ctrl-C (or SIGTERM) stops the running runs
(they close their videos) and starts no more; the table and the contact sheet are still written
for the runs done.

Outputs, in the out folder, per run: `<run>.mp4` (`.gif`, or a `<run>/` PNG folder), its summary
`<run>.json` (`<run>/summary.json`), `<run>.final.png`, `<run>.log`; for the batch: `summary.csv`
and `summary.json` (one row per run: `TABLE_COLUMNS` around the run's parameters) and
`contact_sheet.png`.

Python: `run_batch(load_batch("scenes/batch_maps.toml"), jobs=2)`, or `batch_from_dict({...})`
for a batch built in a script (examples/batch_sweep.py).
"""
from __future__ import annotations

import argparse
import contextlib
import csv
import itertools
import json
import math
import os
import re
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

from sim.scene import SceneError
from sim.scene.file import load_scene, parse_override, read_toml

from app.commands.record import COLOR_MODES, output_kind, parse_size, positive_float, record_overrides, summary_path

FORMATS = ("mp4", "gif", "png")
RESERVED_NAMES = {"summary", "contact_sheet"}  # the batch's own outputs
PATH_KEYS = ("scene", "map")
POLL_S = 0.1
STOP_GRACE_S = 60.0   # how long an interrupted run may take to close its video and write its summary
ERROR_TAIL_LINES = 6
# the table: run, status, the runs' parameters, then these summary keys
TABLE_COLUMNS = ("elements", "bonds", "bonds_broken", "fragment_count", "largest_fragment",
                 "largest_fragment_fraction", "shape_iou", "levels", "strategy", "video_frames", "sim_time_s",
                 "wall_time_s", "build_time_s", "render_time_per_frame_s")
FILE_COLUMNS = ("video", "summary", "final_frame", "log")


# ---------------------------------------------------------------------------------------------
# record settings: the defaults in [batch], per run, or swept


def positive_int(text) -> int:
    """An argparse type (and check) for counts such as --jobs."""
    try:
        value = int(text)
    except (TypeError, ValueError):
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text!r} must be >= 1")
    return value


def _frames(value):
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 0, got {value!r}")
    return value


def _number(value):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise argparse.ArgumentTypeError(f"expected a number, got {value!r}")
    return positive_float(repr(float(value)))


def _size(value):
    if isinstance(value, list) and len(value) == 2 and all(isinstance(v, int) and not isinstance(v, bool) for v in value):
        value = f"{value[0]}x{value[1]}"
    if not isinstance(value, str):
        raise argparse.ArgumentTypeError(f"expected \"WIDTHxHEIGHT\" or [width, height], got {value!r}")
    return parse_size(value)


def _choice(choices):
    def check(value):
        if value not in choices:
            raise argparse.ArgumentTypeError(f"{value!r} is not one of {', '.join(map(repr, choices))}")
        return value
    return check


def _string(value):
    if not isinstance(value, str) or not value:
        raise argparse.ArgumentTypeError(f"expected a non-empty string, got {value!r}")
    return value


SETTINGS = {  # name -> check; arch and precision are checked by the scene (they become sim.* overrides)
    "frames": _frames, "seconds": _number, "fps": _number, "size": _size,
    "color_mode": _choice(COLOR_MODES), "format": _choice(FORMATS), "arch": _string, "precision": _string,
}
BATCH_KEYS = {"name", "out", "columns", *SETTINGS}
RUN_KEYS = {"scene", "map", "name", "set", "sweep", *SETTINGS}


def _checked(check, value, source: str, key: str):
    try:
        return check(value)
    except argparse.ArgumentTypeError as exc:
        raise SceneError(str(exc), source, key) from None


# ---------------------------------------------------------------------------------------------
# the batch and its runs


@dataclass(frozen=True)
class Setting:
    """A value and the batch-file key it came from (what an error about it names)."""
    value: object
    key: str


@dataclass
class BatchRun:
    """One `shatterbox record`: its scene, map, overrides and settings, and where it writes."""
    name: str
    key: str                     # its table in the batch file, e.g. 'runs[1]'
    scene: Path
    map: Optional[Path]
    overrides: list              # [(override text 'section.key=value', batch key)]
    settings: dict               # record setting name -> Setting
    params: dict                 # what this run was given (scene, map, run settings, set and swept keys): value as written
    out_dir: Path
    path_keys: dict = field(default_factory=dict)  # 'scene' / 'map' -> the batch key that gave it

    def setting(self, name: str):
        entry = self.settings.get(name)
        return None if entry is None else entry.value

    @property
    def video(self) -> Path:
        fmt = self.setting("format") or "mp4"
        return self.out_dir / (self.name if fmt == "png" else f"{self.name}.{fmt}")

    @property
    def summary(self) -> Path:
        return summary_path(*output_kind(self._video_arg()))

    @property
    def final_frame(self) -> Path:
        return self.out_dir / f"{self.name}.final.png"

    @property
    def log(self) -> Path:
        return self.out_dir / f"{self.name}.log"

    def _video_arg(self) -> str:
        return f"{self.video}/" if self.setting("format") == "png" else str(self.video)

    def record_argv(self) -> list[str]:
        """The `shatterbox record` arguments of this run."""
        argv = ["record", str(self.scene), "--out", self._video_arg(), "--quiet"]
        flags = {"frames": "--frames", "seconds": "--seconds", "fps": "--fps", "color_mode": "--color-mode",
                 "arch": "--arch", "precision": "--precision"}
        for name, flag in flags.items():
            if self.setting(name) is not None:
                argv += [flag, str(self.setting(name))]
        if self.setting("size") is not None:
            argv += ["--size", "{}x{}".format(*self.setting("size"))]
        if self.map is not None:
            argv += ["--map", str(self.map)]
        for text, _ in self.overrides:
            argv += ["--set", text]
        return argv


@dataclass
class Batch:
    name: str
    source: str
    out: Path
    runs: list
    columns: Optional[int] = None  # contact sheet columns; None: a near-square grid


def load_batch(path, out=None) -> Batch:
    """Read and check a TOML batch file; `out` (a folder) replaces its [batch] out."""
    path = Path(path)
    source = str(path)
    data = read_toml(path)
    return batch_from_dict(data, source, base_dir=path.parent, out=out, default_name=path.stem)


def batch_from_dict(data: dict, source: str = "<batch>", base_dir=".", out=None, default_name: str = "batch") -> Batch:
    """A checked Batch from the parsed TOML of a batch file; paths in it are taken from base_dir."""
    base_dir = Path(base_dir)
    _check_keys(data, {"batch", "runs"}, source, "", "section")
    head = _table(data.get("batch", {}), source, "batch")
    _check_keys(head, BATCH_KEYS, source, "batch")
    name = _safe_name(_checked(_string, head.get("name", default_name), source, "batch.name"), source, "batch.name")
    defaults = _settings(head, source, "batch")
    if out is not None:
        out_dir = Path(out)
    elif "out" in head:
        out_dir = base_dir / _checked(_string, head["out"], source, "batch.out")
    else:
        out_dir = Path("recordings") / name
    columns = _checked(positive_int, head["columns"], source, "batch.columns") if "columns" in head else None
    tables = data.get("runs")
    if not isinstance(tables, list) or not tables or not all(isinstance(t, dict) for t in tables):
        raise SceneError("needs at least one [[runs]] table (with a scene)", source, "runs")
    runs = []
    for index, table in enumerate(tables):
        expanded, axes = _expand(table, f"runs[{index}]", defaults, base_dir, out_dir, source)
        runs += expanded
        if columns is None and axes:
            columns = len(axes[-1][1])  # the product's last key varies fastest: along a row
    _check_unique_names(runs, source)
    for run in runs:
        _check_run_scene(run, source)
    return Batch(name=name, source=source, out=out_dir, runs=runs, columns=columns)


def _table(value, source, key) -> dict:
    if not isinstance(value, dict):
        raise SceneError(f"must be a table, got {value!r}", source, key)
    return value


def _check_keys(table: dict, allowed, source: str, where: str, what: str = "key"):
    for key in table:
        if key not in allowed:
            raise SceneError(f"unknown {what}; allowed: {', '.join(sorted(allowed))}", source,
                             f"{where}.{key}" if where else key)


def _safe_name(text: str, source: str, key: str) -> str:
    """A name usable as a file name: other characters become '-'."""
    name = re.sub(r"[^A-Za-z0-9._=+-]+", "-", text).strip("-.")
    if not name:
        raise SceneError(f"{text!r} gives an empty file name", source, key)
    if name in RESERVED_NAMES:
        raise SceneError(f"{name!r} is the name of a batch output; choose another", source, key)
    return name


def _flat(table: dict, prefix: str = ""):
    """(dotted key, value) pairs of a possibly nested table: {fracture = {n = 1}} -> ('fracture.n', 1)."""
    for key, value in table.items():
        full = f"{prefix}.{key}" if prefix else key
        if isinstance(value, dict):
            yield from _flat(value, full)
        else:
            yield full, value


def _settings(table: dict, source: str, where: str) -> dict:
    """The record settings a table gives: name -> Setting."""
    found = {name: Setting(_checked(check, table[name], source, f"{where}.{name}"), f"{where}.{name}")
             for name, check in SETTINGS.items() if name in table}
    if "frames" in found and "seconds" in found:
        raise SceneError("give frames or seconds, not both", source, f"{where}.seconds")
    return found


def _merge_settings(base: dict, more: dict) -> dict:
    """Settings of `more` over those of `base`; frames and seconds replace each other."""
    merged = dict(base)
    if "frames" in more or "seconds" in more:
        merged.pop("frames", None)
        merged.pop("seconds", None)
    merged.update(more)
    return merged


def _is_scene_key(key: str) -> bool:
    return "." in key  # section.key or shots[i].key


def _run_overrides(table: dict, source: str, key: str) -> list:
    """[(scene key, value, batch key)] of a run's `set`, a table or a list of 'key=value' strings."""
    given = table.get("set", {})
    if isinstance(given, dict):
        entries = [(k, v, f"{key}.set.{k}") for k, v in _flat(given)]
    elif isinstance(given, list):
        entries = []
        for i, text in enumerate(given):
            if not isinstance(text, str):
                raise SceneError(f"expected a 'section.key=value' string, got {text!r}", source, f"{key}.set[{i}]")
            try:
                path, value = parse_override(text)
            except SceneError as exc:
                raise SceneError(_message(exc), source, f"{key}.set[{i}]") from None
            entries.append((".".join(path), value, f"{key}.set[{i}]"))
    else:
        raise SceneError(f"must be a table {{\"section.key\" = value}} or a list of 'section.key=value' strings, "
                         f"got {given!r}", source, f"{key}.set")
    for scene_key, _, batch_key in entries:
        if not _is_scene_key(scene_key):
            hint = " (a record setting: give it in the run table itself)" if scene_key in SETTINGS else ""
            raise SceneError(f"not a scene key section.key{hint}", source, batch_key)
    return entries


def _sweep(table: dict, overrides: list, source: str, key: str) -> list:
    """[(name, [values], batch key)] of a run's sweep, settings checked value by value."""
    given = _table(table.get("sweep", {}), source, f"{key}.sweep")
    fixed = set(table) | {scene_key for scene_key, _, _ in overrides}
    axes = []
    for name, values in _flat(given):
        where = f"{key}.sweep.{name}"
        if not (name in SETTINGS or name in PATH_KEYS or _is_scene_key(name)):
            raise SceneError(f"cannot sweep this; sweep scene, map, a record setting ({', '.join(SETTINGS)}) "
                             f"or a scene key such as fracture.n", source, where)
        if not isinstance(values, list) or not values:
            raise SceneError(f"expected a non-empty list of values, got {values!r}", source, where)
        if name in fixed:
            raise SceneError("is given in the run too; give it once", source, where)
        check = SETTINGS.get(name) or (_string if name in PATH_KEYS else None)
        if check is not None:
            values = [_checked(check, v, source, f"{where}[{i}]") for i, v in enumerate(values)]
        axes.append((name, values, where))
    return axes


def _expand(table: dict, key: str, defaults: dict, base_dir: Path, out_dir: Path, source: str):
    """The runs of one [[runs]] table, one per combination of its sweep, and the sweep's axes."""
    _check_keys(table, RUN_KEYS, source, key)
    overrides = _run_overrides(table, source, key)
    axes = _sweep(table, overrides, source, key)
    swept = {name for name, _, _ in axes}
    if "scene" not in table and "scene" not in swept:
        raise SceneError("missing: every run needs a scene file", source, f"{key}.scene")
    given_name = _safe_name(_checked(_string, table["name"], source, f"{key}.name"), source, f"{key}.name") \
        if "name" in table else None
    fixed = {name: Setting(_checked(_string, table[name], source, f"{key}.{name}"), f"{key}.{name}")
             for name in PATH_KEYS if name in table}
    run_settings = _merge_settings(defaults, _settings(table, source, key))
    runs = []
    for combo in itertools.product(*(values for _, values, _ in axes)):
        chosen = {name: Setting(value, where) for (name, _, where), value in zip(axes, combo)}
        paths = {**fixed, **{k: v for k, v in chosen.items() if k in PATH_KEYS}}
        settings = _merge_settings(run_settings, {k: v for k, v in chosen.items() if k in SETTINGS})
        scene_overrides = overrides + [(k, s.value, s.key) for k, s in chosen.items() if _is_scene_key(k)]
        params = {name: s.value for name, s in paths.items()}
        params.update({name: table[name] for name in SETTINGS if name in table})
        params.update({k: value for k, value, _ in scene_overrides})
        params.update({k: s.value for k, s in chosen.items() if k in SETTINGS})
        runs.append(BatchRun(
            name=_run_name(given_name, paths, axes, combo, source, key), key=key,
            scene=_existing(base_dir, paths["scene"], source), out_dir=out_dir,
            map=_existing(base_dir, paths["map"], source) if "map" in paths else None,
            overrides=[(f"{k}={toml_value(v)}", where) for k, v, where in scene_overrides],
            settings=settings, params=params, path_keys={name: s.key for name, s in paths.items()}))
    return runs, axes


def _existing(base_dir: Path, entry: Setting, source: str) -> Path:
    path = base_dir / entry.value
    if not path.is_file():
        raise SceneError(f"file not found: {str(path)!r}", source, entry.key)
    return path


def _run_name(given: Optional[str], paths: dict, axes: list, combo: tuple, source: str, key: str) -> str:
    """The run's name, then a piece per swept key: 'star_n=0.001' (scene and map by their stem)."""
    pieces = [given] if given else ([] if any(n == "scene" for n, _, _ in axes) else [Path(paths["scene"].value).stem])
    for (name, _, _), value in zip(axes, combo):
        pieces.append(Path(value).stem if name in PATH_KEYS else f"{name.split('.')[-1]}={display(value)}")
    return _safe_name("_".join(pieces), source, f"{key}.name")


def _check_unique_names(runs: list, source: str):
    first = {}
    for run in runs:
        if run.name in first:
            raise SceneError(f"two runs are named {run.name!r} ({first[run.name]} and {run.key}): their outputs "
                             f"would overwrite each other; give them a name", source, f"{run.key}.name")
        first[run.name] = run.key


def _message(exc: SceneError) -> str:
    """A SceneError's text without its 'source: key: ' prefix."""
    prefix = f"{exc.source}: {exc.key}: " if exc.key else f"{exc.source}: "
    text = str(exc)
    return text[len(prefix):] if text.startswith(prefix) else text


def _run_scene_overrides(run: BatchRun, upto: Optional[int] = None) -> list:
    """The scene overrides `shatterbox record` will apply for this run (the first `upto` of the run's own)."""
    args = argparse.Namespace(map=str(run.map) if run.map else None, arch=run.setting("arch"),
                              precision=run.setting("precision"), fps=run.setting("fps"),
                              overrides=[text for text, _ in run.overrides[:upto]])
    return record_overrides(args)


def _check_run_scene(run: BatchRun, source: str):
    """Load the run's scene as `shatterbox record` will; on a problem, name the batch key behind it."""
    try:
        load_scene(run.scene, _run_scene_overrides(run))
        return
    except SceneError as exc:
        failure, key = exc, run.key
    # the culprit: the scene file itself, its map and settings, or the first of its overrides that breaks it
    attempts = [(run.path_keys["scene"], []), (None, _run_scene_overrides(run, upto=0))]
    attempts += [(where, _run_scene_overrides(run, upto=i + 1)) for i, (_, where) in enumerate(run.overrides)]
    for where, overrides in attempts:
        try:
            load_scene(run.scene, overrides)
        except SceneError as exc:
            failure, key = exc, where or _setting_key(run, exc.key)
            break
    raise SceneError(f"{_message(failure)} (run {run.name!r}: scene {str(run.scene)!r}, key {failure.key or '-'})",
                     source, key) from None


SETTING_SCENE_KEYS = {"map": "fracture.map", "arch": "sim.arch", "precision": "sim.precision",
                      "fps": "sim.frame_rate_hz"}  # what --map, --arch, --precision and --fps set


def _setting_key(run: BatchRun, scene_key: str) -> str:
    """The batch key of the map or record setting that set `scene_key` (else of the run)."""
    keys = {name: s.key for name, s in run.settings.items()} | run.path_keys
    named = [keys[name] for name, key in SETTING_SCENE_KEYS.items() if name in keys and key == scene_key]
    given = [keys[name] for name in SETTING_SCENE_KEYS if name in keys]
    return (named or given or [run.key])[0]


def toml_value(value) -> str:
    """A TOML literal for a value read from TOML: the value part of a --set override."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)  # inf and nan are TOML too
    if isinstance(value, str):
        return json.dumps(value)  # JSON string escapes are TOML basic-string escapes
    if isinstance(value, list):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{json.dumps(k)} = {toml_value(v)}" for k, v in value.items()) + "}"
    return value.isoformat()  # TOML dates and times


def display(value) -> str:
    """A parameter value as a short text: 0.001, 30, star, [0, 0, -20]."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(display(v) for v in value) + "]"
    return str(value)


# ---------------------------------------------------------------------------------------------
# running


@dataclass
class RunResult:
    run: BatchRun
    status: str                    # ok | failed | interrupted
    exit_code: Optional[int]
    error: str = ""                # the tail of the run's log when it did not finish
    summary: Optional[dict] = None
    wall_s: float = 0.0


@dataclass
class BatchResult:
    batch: Batch
    results: list                  # RunResult of every run started, in batch order
    not_started: list              # BatchRun left when the batch was interrupted
    interrupted: bool
    wall_s: float
    table_csv: Optional[Path] = None
    table_json: Optional[Path] = None
    contact_sheet: Optional[Path] = None
    rows: list = field(default_factory=list)

    @property
    def failed(self) -> list:
        return [r for r in self.results if r.status == "failed"]

    @property
    def exit_code(self) -> int:
        """130 interrupted, 1 a run failed, 0 all ok (the `shatterbox batch` exit code)."""
        return 130 if self.interrupted else 1 if self.failed else 0


@dataclass
class _Job:
    run: BatchRun
    proc: subprocess.Popen
    log: object
    started: float


def run_batch(batch: Batch, jobs: int = 1, progress: bool = True) -> BatchResult:
    """Record every run (`jobs` at once), then write the table and the contact sheet."""
    from tqdm import tqdm

    if jobs < 1:
        raise ValueError(f"jobs must be >= 1, got {jobs}")
    _make_out_dir(batch)
    env = _job_env(jobs)
    pending, running, done = list(batch.runs), [], []
    interrupted = False
    t0 = time.perf_counter()
    bar = tqdm(total=len(pending), unit="run", desc=f"batch {batch.name}", file=sys.stderr,
               disable=not progress or None)
    with _sigterm_as_ctrl_c():
        try:
            while pending or running:
                while pending and len(running) < jobs:
                    running.append(_start(pending.pop(0), env))
                time.sleep(POLL_S)
                for job in [j for j in running if j.proc.poll() is not None]:
                    running.remove(job)
                    done.append(_finish(job))
                    bar.update(1)
                    if done[-1].status != "ok":
                        bar.write(f"shatterbox: run {job.run.name} failed (exit code {job.proc.returncode}); "
                                  f"log: {job.run.log}", file=sys.stderr)
                        bar.set_postfix(failed=sum(r.status != "ok" for r in done))
        except KeyboardInterrupt:
            interrupted = True
            bar.write(f"shatterbox: interrupted; stopping {len(running)} running run(s), starting no more",
                      file=sys.stderr)
            _stop(running)
            done += [_finish(job, interrupted=True) for job in running]
        finally:
            bar.close()
    order = {id(run): i for i, run in enumerate(batch.runs)}
    done.sort(key=lambda r: order[id(r.run)])
    result = BatchResult(batch, done, pending, interrupted, time.perf_counter() - t0)
    write_outputs(result)
    return result


@contextlib.contextmanager
def _sigterm_as_ctrl_c():
    """SIGTERM stops the batch as Ctrl-C does: the runs are in sessions of their own, so only the
    batch can stop them, and a killed batch would leave them running."""
    def interrupt(signum, frame):
        raise KeyboardInterrupt

    try:
        previous = signal.signal(signal.SIGTERM, interrupt)
    except ValueError:  # not the main thread, where Python cannot take signals
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _make_out_dir(batch: Batch):
    try:
        batch.out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise SceneError(f"cannot create the output folder {str(batch.out)!r}: {exc.strerror or exc}",
                         batch.source, "batch.out") from None
    if not os.access(batch.out, os.W_OK | os.X_OK):
        raise SceneError(f"the output folder {str(batch.out)!r} is not writable", batch.source, "batch.out")


def _job_env(jobs: int) -> dict:
    """The environment of every run: its share of the CPU threads, and this very `app` package."""
    env = dict(os.environ)
    threads = str(max(1, (os.cpu_count() or 1) // jobs))
    env["SHATTERBOX_CPU_THREADS"] = threads
    env.setdefault("LP_NUM_THREADS", threads)  # lavapipe's render threads (software Vulkan)
    env["PYTHONUNBUFFERED"] = "1"  # a live log, to follow a long run
    package_root = str(Path(__file__).resolve().parents[1])
    env["PYTHONPATH"] = os.pathsep.join(p for p in (package_root, env.get("PYTHONPATH")) if p)
    return env


def _start(run: BatchRun, env: dict) -> _Job:
    for stale in (run.summary, run.final_frame):  # a re-run must not report an old run's results
        stale.unlink(missing_ok=True)
    log = open(run.log, "w", encoding="utf-8")
    command = [sys.executable, "-m", "app", *run.record_argv()]
    log.write("shatterbox " + " ".join(_quote(a) for a in command[3:]) + "\n")
    log.flush()
    # a session of its own: Ctrl-C reaches the batch only, which then stops each run once
    proc = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=env,
                            start_new_session=True)
    return _Job(run, proc, log, time.perf_counter())


def _quote(arg: str) -> str:
    return arg if re.fullmatch(r"[A-Za-z0-9._=+/:,-]+", arg) else "'" + arg.replace("'", "'\\''") + "'"


def _stop(running: list):
    for job in running:
        if job.proc.poll() is None:
            job.proc.send_signal(signal.SIGINT)  # record closes its video and writes its summary
    deadline = time.monotonic() + STOP_GRACE_S
    for job in running:
        try:
            job.proc.wait(timeout=max(0.1, deadline - time.monotonic()))
        except (subprocess.TimeoutExpired, KeyboardInterrupt):
            job.proc.kill()
            job.proc.wait()


def _finish(job: _Job, interrupted: bool = False) -> RunResult:
    job.log.close()
    code = job.proc.returncode
    _save_final_frame(job.run)
    summary = None
    if job.run.summary.is_file():
        try:
            summary = json.loads(job.run.summary.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            summary = None
    if code == 0 and summary is not None and summary.get("completed"):
        status = "ok"
    else:
        status = "interrupted" if interrupted or code == 130 else "failed"
    error = "" if status == "ok" else _error_tail(job.run.log, code)
    return RunResult(job.run, status, code, error, summary, time.perf_counter() - job.started)


def _save_final_frame(run: BatchRun):
    """The last frame of the run's video (an interrupted one's too) as <run>.final.png."""
    import imageio.v2 as iio

    if run.setting("format") == "png":
        frames = sorted(run.video.glob("frame_*.png"))
        if frames:
            run.final_frame.write_bytes(frames[-1].read_bytes())
        return
    last = None
    try:
        with iio.get_reader(run.video) as reader:
            for last in reader:
                pass
    except Exception:  # noqa: BLE001  (no video, or a broken one: the run has no picture)
        return
    if last is not None:
        iio.imwrite(run.final_frame, last[..., :3])


def _error_tail(log: Path, code: Optional[int]) -> str:
    try:
        lines = [ln.rstrip() for ln in log.read_text(encoding="utf-8", errors="replace").splitlines() if ln.strip()]
    except OSError:
        lines = []
    lines = [ln for ln in lines[1:] if not ln.startswith("[Taichi]")][-ERROR_TAIL_LINES:]  # line 0: the command
    if code is not None and code < 0:
        lines.append(f"killed by signal {signal.Signals(-code).name}")
    elif not lines:
        lines.append(f"exit code {code}")
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------------
# the table, the contact sheet and the report


def table_rows(result: BatchResult) -> list[dict]:
    """One row per run started: run, status, exit code, error, its parameters, summary keys, files."""
    param_names = list(dict.fromkeys(name for r in result.results for name in r.run.params))
    rows = []
    for r in result.results:
        s = r.summary or {}
        fragments = s.get("fragments") or [None]
        row = {"run": r.run.name, "status": r.status, "exit_code": r.exit_code, "error": r.error}
        row.update({name: r.run.params.get(name) for name in param_names})
        row.update({name: _finite(s.get(name)) for name in TABLE_COLUMNS})
        row["largest_fragment"] = fragments[0]
        row["run_time_s"] = round(r.wall_s, 3)  # the whole process: start-up, build, simulation, video
        row.update(video=str(r.run.video), summary=str(r.run.summary) if r.summary is not None else None,
                   final_frame=str(r.run.final_frame) if r.run.final_frame.is_file() else None, log=str(r.run.log))
        rows.append(row)
    return rows


def _finite(value):
    """NaN and infinities (a fit with too few fragments) become None: JSON has no NaN."""
    return None if isinstance(value, float) and not math.isfinite(value) else value


def write_outputs(result: BatchResult):
    """summary.csv, summary.json and contact_sheet.png in the batch's out folder."""
    out = result.batch.out
    result.rows = table_rows(result)
    result.table_json = out / "summary.json"
    result.table_json.write_text(json.dumps(result.rows, indent=2, allow_nan=False, default=str) + "\n",
                                 encoding="utf-8")
    result.table_csv = out / "summary.csv"
    with open(result.table_csv, "w", newline="", encoding="utf-8") as f:
        columns = list(result.rows[0]) if result.rows else ["run", "status"]
        writer = csv.DictWriter(f, fieldnames=columns)
        writer.writeheader()
        writer.writerows({k: _csv_value(v) for k, v in row.items()} for row in result.rows)
    result.contact_sheet = _write_contact_sheet(result, out / "contact_sheet.png")


def _csv_value(value):
    if value is None:
        return ""
    if isinstance(value, (list, dict, bool)):
        return toml_value(value)
    return value


def _write_contact_sheet(result: BatchResult, path: Path) -> Path:
    from app.render.contact_sheet import Cell, save_contact_sheet

    runs = [r.run for r in result.results]
    varying = [name for name in dict.fromkeys(n for run in runs for n in run.params)
               if len({display(run.params.get(name)) for run in runs}) > 1]
    shared = [_label(n, v) for n, v in (runs[0].params.items() if runs else []) if n not in varying]
    cells = []
    for r in result.results:
        label = [_label(n, r.run.params.get(n)) for n in varying] or [r.run.name]
        failed = r.status != "ok"
        detail = f"{r.status.upper()}: {r.error.splitlines()[-1]}" if failed and r.error else _results_line(r.summary)
        cells.append(Cell(image=r.run.final_frame if r.run.final_frame.is_file() else None, label=label,
                          detail=detail, failed=failed, lines=[r.status.upper(), *r.error.splitlines()]))
    ok, total = sum(r.status == "ok" for r in result.results), len(result.batch.runs)
    title = f"{result.batch.name}: {total} runs" if ok == total else f"{result.batch.name}: {ok} of {total} runs ok"
    return save_contact_sheet(path, cells, result.batch.columns, title, "   ".join(shared))


def _label(name: str, value) -> str:
    """'star' for a scene or map, 'n = 0.001' for a setting or scene key."""
    if name in PATH_KEYS:
        return Path(str(value)).stem if value is not None else f"no {name}"
    return f"{name.split('.')[-1]} = {'-' if value is None else display(value)}"


def _results_line(summary: Optional[dict]) -> str:
    if not summary:
        return ""
    parts = []
    if summary.get("shape_iou") is not None:
        parts.append(f"IoU {summary['shape_iou']:.2f}")
    parts.append(f"{summary.get('fragment_count', len(summary.get('fragments', [])))} fragments")
    if summary.get("bonds"):
        parts.append(f"{100.0 * summary['bonds_broken'] / summary['bonds']:.0f}% bonds broken")
    return "   ".join(parts)


def report(result: BatchResult) -> str:
    """The text printed at the end of `shatterbox batch`: counts, outputs, failed runs and their log tails."""
    b = result.batch
    ok = sum(r.status == "ok" for r in result.results)
    lines = [f"shatterbox: batch {b.name}: {ok} of {len(b.runs)} runs ok in {result.wall_s:.1f} s; wrote "
             f"{result.table_csv}, {result.table_json.name} and {result.contact_sheet.name}"]
    for r in result.results:
        if r.status != "ok":
            lines.append(f"  {r.status} run {r.run.name} (exit code {r.exit_code}, log {r.run.log}):")
            lines += [f"    | {line}" for line in r.error.splitlines()]
    if result.not_started:
        lines.append(f"  not started: {', '.join(run.name for run in result.not_started)}")
    return "\n".join(lines)


def batch_command(args) -> int:
    """`shatterbox batch BATCH.toml [--jobs N] [--out DIR] [--quiet]`; returns the exit code."""
    batch = load_batch(args.batch, out=args.out)
    result = run_batch(batch, jobs=args.jobs, progress=not args.quiet)
    print(report(result), file=sys.stderr)
    return result.exit_code
