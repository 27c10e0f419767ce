"""A batch file's runs: its `[[runs]]` tables expanded into named `shatterbox record` runs (one per
combination of a sweep), each checked before anything runs.

Every check happens at load time, each run's scene with its overrides through
`sim.scene.file.load_scene` as `shatterbox record` will load it; a problem raises `SceneError`
naming the batch file and the dotted key, e.g. `runs[1].sweep.fracture.n` (the command exits 2).
"""
from __future__ import annotations

import argparse
import dataclasses
import itertools
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

from sim.scene import SceneError
from sim.scene.file import load_scene, parse_override, read_toml

from app.commands.batch.spec import (PATH_KEYS, RECORD_SETTINGS, SECTION_CLASSES, BatchSection, RecordSettings,
                                     RunSection, Setting, as_table, check_key, check_keys, display, key_fields,
                                     read_section, toml_value)
from app.commands.record import output_kind, record_overrides, summary_path

RESERVED_NAMES = {"summary", "contact_sheet"}  # the batch's own outputs
# what --map, --fps, --arch and --precision set in the scene: an error there is blamed on the setting
SETTING_SCENE_KEYS = {f.name: f.metadata["like"] for cls in (RunSection, RecordSettings)
                      for f in dataclasses.fields(cls) if f.metadata["like"]}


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
        """The `shatterbox record` arguments of this run (--overwrite: the batch decides what its
        folder keeps, and a run it starts replaces that run's unfinished attempt)."""
        argv = ["record", str(self.scene), "--out", self._video_arg(), "--quiet", "--overwrite"]
        for name, f in key_fields(RecordSettings).items():
            value = self.setting(name)
            if value is not None and f.metadata["flag"]:
                argv += [f.metadata["flag"], "{}x{}".format(*value) if name == "size" else str(value)]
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
    return batch_from_dict(read_toml(path), str(path), base_dir=path.parent, out=out, default_name=path.stem)


def batch_from_dict(data: dict, source: str = "<batch>", base_dir=".", out=None, default_name: str = "batch") -> Batch:
    """A checked Batch from the parsed TOML of a batch file; paths in it are taken from base_dir."""
    base_dir = Path(base_dir)
    check_keys(data, SECTION_CLASSES, source, "", "section")
    head, defaults = read_section(BatchSection, data.get("batch", {}), source, "batch")
    name = safe_name(head.name or default_name, source, "batch.name")
    if out is not None:
        out_dir = Path(out)
    elif head.out is not None:
        out_dir = base_dir / head.out
    else:
        out_dir = Path("recordings") / name
    columns = head.columns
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


def safe_name(text: str, source: str, key: str) -> str:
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


def _run_overrides(given, source: str, key: str) -> list:
    """[(scene key, value, batch key)] of a run's `set`, a table or a list of 'key=value' strings."""
    if given is None:
        entries = []
    elif isinstance(given, dict):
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
            hint = " (a record setting: give it in the run table itself)" if scene_key in RECORD_SETTINGS else ""
            raise SceneError(f"not a scene key section.key{hint}", source, batch_key)
    return entries


def _sweep(given, fixed: set, source: str, key: str) -> list:
    """[(name, [values], batch key)] of a run's sweep, settings and paths checked value by value."""
    axes = []
    for name, values in _flat(as_table({} if given is None else given, source, f"{key}.sweep")):
        where = f"{key}.sweep.{name}"
        if not (name in RECORD_SETTINGS or name in PATH_KEYS or _is_scene_key(name)):
            raise SceneError(f"cannot sweep this; sweep scene, map, a record setting ({', '.join(RECORD_SETTINGS)}) "
                             f"or a scene key such as fracture.n", source, where)
        if not isinstance(values, list) or not values:
            raise SceneError(f"expected a non-empty list of values, got {values!r}", source, where)
        if name in fixed:
            raise SceneError("is given in the run too; give it once", source, where)
        if not _is_scene_key(name):  # scene keys are checked by the scene, with the run's other overrides
            cls = RecordSettings if name in RECORD_SETTINGS else RunSection
            values = [check_key(cls, name, v, source, f"{where}[{i}]") for i, v in enumerate(values)]
        axes.append((name, values, where))
    return axes


def _expand(table: dict, key: str, defaults: dict, base_dir: Path, out_dir: Path, source: str):
    """The runs of one [[runs]] table, one per combination of its sweep, and the sweep's axes."""
    section, own_settings = read_section(RunSection, table, source, key)
    overrides = _run_overrides(section.set, source, key)
    axes = _sweep(section.sweep, set(table) | {scene_key for scene_key, _, _ in overrides}, source, key)
    swept = {name for name, _, _ in axes}
    if section.scene is None and "scene" not in swept:
        raise SceneError("missing: every run needs a scene file", source, f"{key}.scene")
    given_name = safe_name(section.name, source, f"{key}.name") if section.name is not None else None
    fixed = {name: Setting(getattr(section, name), f"{key}.{name}") for name in PATH_KEYS
             if getattr(section, name) is not None}
    run_settings = _merge_settings(defaults, own_settings)
    runs = []
    for combo in itertools.product(*(values for _, values, _ in axes)):
        chosen = {name: Setting(value, where) for (name, _, where), value in zip(axes, combo)}
        paths = {**fixed, **{k: v for k, v in chosen.items() if k in PATH_KEYS}}
        settings = _merge_settings(run_settings, {k: v for k, v in chosen.items() if k in RECORD_SETTINGS})
        scene_overrides = overrides + [(k, s.value, s.key) for k, s in chosen.items() if _is_scene_key(k)]
        params = {name: s.value for name, s in paths.items()}
        params.update({name: table[name] for name in RECORD_SETTINGS if name in table})  # as written
        params.update({k: value for k, value, _ in scene_overrides})
        params.update({k: s.value for k, s in chosen.items() if k in RECORD_SETTINGS})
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
    return safe_name("_".join(pieces), source, f"{key}.name")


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


def _setting_key(run: BatchRun, scene_key: str) -> str:
    """The batch key of the map or record setting that set `scene_key` (else of the run)."""
    keys = {name: s.key for name, s in run.settings.items()} | run.path_keys
    named = [keys[name] for name, key in SETTING_SCENE_KEYS.items() if name in keys and key == scene_key]
    given = [keys[name] for name in SETTING_SCENE_KEYS if name in keys]
    return (named or given or [run.key])[0]
