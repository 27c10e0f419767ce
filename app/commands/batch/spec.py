"""The batch file's keys: dataclasses whose fields carry unit, allowed range or choices and doc, as
the scene's do (sim/scene/spec.py), and the checks of a batch file's tables against them.

A key's default is None, "not given": then `shatterbox record` (or the batch) uses its own default,
which the field's `default_doc` names. docs/batch.md's key tables are generated from these fields
(app/commands/batch/docs.py); values are checked by the scene's own `check_value`, so a bad value
reads like a bad scene value: file, dotted key, what is allowed.
"""
from __future__ import annotations

import argparse
import dataclasses
import functools
import json
from dataclasses import dataclass
from typing import Optional

from sim.scene import SECTIONS, SceneError, check_value
from sim.scene.spec import param

from app.commands.record import COLOR_MODES, parse_size

FORMATS = ("mp4", "gif", "png")
PATH_KEYS = ("scene", "map")  # file paths, relative to the batch file
LIMITS = ("lo", "hi", "lo_open", "choices")


def scene_field(scene_key: str) -> dataclasses.Field:
    """The field of a scene key such as 'sim.arch'."""
    section, name = scene_key.split(".")
    return {f.name: f for f in dataclasses.fields(SECTIONS[section])}[name]


def batch_key(kind, doc: str, unit: str = "", *, like: str = "", flag: str = "", parse=None, default_doc: str = "-",
              type_doc: str = "", allowed_doc: str = "", **limits):
    """A batch-file key: the metadata of the scene's `param` (unit, doc, lo / hi / choices) and

    kind: the value's type (int, float, str; None: a table that the run expansion reads itself);
    like: the scene key it becomes (`--fps` sets sim.frame_rate_hz), whose unit and range it takes;
    flag: the `shatterbox record` flag it becomes; parse(value, source, key): a checker for a value
    `check_value` cannot check; default_doc, type_doc, allowed_doc: docs/batch.md's texts, where the
    default, the kind or the range do not say it.
    """
    if like:
        scene_meta = scene_field(like).metadata
        unit, limits = scene_meta["unit"], {k: scene_meta[k] for k in LIMITS}
    meta = dict(param(None, unit, doc, **limits).metadata, kind=kind, like=like, flag=flag, parse=parse,
                default_doc=default_doc, type_doc=type_doc, allowed_doc=allowed_doc)
    return dataclasses.field(default=None, metadata=meta)


def _size(value, source: str, key: str) -> tuple[int, int]:
    if isinstance(value, list) and len(value) == 2 and all(isinstance(v, int) and not isinstance(v, bool) for v in value):
        value = f"{value[0]}x{value[1]}"
    if not isinstance(value, str):
        raise SceneError(f"expected \"WIDTHxHEIGHT\" or [width, height], got {value!r}", source, key)
    try:
        return parse_size(value)
    except argparse.ArgumentTypeError as exc:
        raise SceneError(str(exc), source, key) from None


@dataclass
class RecordSettings:
    """What each run's `shatterbox record` is told. Allowed in `[batch]` (defaults of every run), in a
    `[[runs]]` table (its runs) and in a `sweep`."""
    frames: Optional[int] = batch_key(int, "frames to record", flag="--frames", lo=0,
                                      default_doc="the scene's `sim.frames`")
    seconds: Optional[float] = batch_key(float, "simulated seconds to record, instead of frames", "s",
                                         flag="--seconds", lo=0.0, lo_open=True)
    fps: Optional[float] = batch_key(float, "frames per second of the video, also the simulated frame rate",
                                     flag="--fps", like="sim.frame_rate_hz",
                                     default_doc="the scene's `sim.frame_rate_hz`")
    size: Optional[tuple] = batch_key(str, "video width and height", "px", flag="--size", parse=_size,
                                      default_doc="`1280x720`", type_doc='`"WxH"` or `[W, H]`',
                                      allowed_doc="even, <= 8192")
    color_mode: Optional[str] = batch_key(str, "what the elements' colours show", flag="--color-mode",
                                          choices=COLOR_MODES, default_doc="`material`")
    format: Optional[str] = batch_key(str, "the video: `png` is a folder of frames (the `--out` extension)",
                                      choices=FORMATS, default_doc="`mp4`")
    arch: Optional[str] = batch_key(str, "Taichi backend", flag="--arch", like="sim.arch",
                                    default_doc="the scene's `sim.arch`")
    precision: Optional[str] = batch_key(str, "floating-point precision", flag="--precision", like="sim.precision",
                                         default_doc="the scene's `sim.precision`")


@dataclass
class BatchSection:
    """`[batch]`: the batch's name, output folder and contact sheet; also the record settings, as the
    defaults of every run."""
    name: Optional[str] = batch_key(str, "the batch's name: contact sheet title, default output folder",
                                    default_doc="the file's stem")
    out: Optional[str] = batch_key(str, "output folder, relative to the batch file; `--out DIR` wins",
                                   default_doc="`recordings/<name>/` (from the working folder)")
    columns: Optional[int] = batch_key(int, "contact sheet columns", lo=1,
                                       default_doc="the number of values of the last key of the first `sweep` (so "
                                                   "a row holds one combination of the other keys); without a "
                                                   "sweep a near-square grid")


@dataclass
class RunSection:
    """`[[runs]]`: one table per run, or per sweep; also the record settings, for its runs."""
    scene: Optional[str] = batch_key(str, "scene file (required unless swept)")
    map: Optional[str] = batch_key(str, "brittleness map, like `--map` (implies `fracture.strategy = "
                                        "\"hierarchical\"` unless `set` says otherwise)", like="fracture.map")
    name: Optional[str] = batch_key(str, "the run's name; with a sweep, the start of every expanded run's name",
                                    default_doc="the scene file's stem")
    set: Optional[object] = batch_key(None, "scene overrides, exactly `--set` "
                                            "(`\"shots[0].velocity_m_s\" = [0, 0, -20]`)",
                                      type_doc="table `{\"section.key\" = value}` (nested tables work: "
                                               "`{fracture = {n = 30}}`) or list of `\"section.key=value\"` strings")
    sweep: Optional[dict] = batch_key(None, "one run per combination of the values (Cartesian product, the last "
                                            "key varying fastest); a key is `scene`, `map`, a record setting, or a "
                                            "scene key (`fracture.n`)", type_doc="table of lists")


SECTION_CLASSES = {"batch": BatchSection, "runs": RunSection}  # the batch file's top-level tables


def key_fields(cls) -> dict[str, dataclasses.Field]:
    return {f.name: f for f in dataclasses.fields(cls)}


RECORD_SETTINGS = tuple(key_fields(RecordSettings))


@functools.cache
def _typed_twin(cls):
    """`check_value` takes a field's type from its default, but a batch key's default is None (not
    given); its values are checked against a twin class whose defaults are the zero values of the kinds."""
    fields = [(f.name, f.metadata["kind"], dataclasses.field(default=f.metadata["kind"](), metadata=f.metadata))
              for f in dataclasses.fields(cls) if f.metadata["kind"] in (int, float, str)]
    return dataclasses.make_dataclass(f"{cls.__name__}Values", fields)


def check_key(cls, name: str, value, source: str, key: str):
    """A batch-file value checked against its field's metadata (type, range, choices) as scene values
    are; returns it converted, else raises SceneError naming the file and the key."""
    meta = key_fields(cls)[name].metadata
    if meta["parse"] is not None:
        return meta["parse"](value, source, key)
    value = check_value(_typed_twin(cls), name, value, source, key)
    if value == "":  # an empty name, path or choice is never meant
        raise SceneError("expected a non-empty string", source, key)
    return value


@dataclass(frozen=True)
class Setting:
    """A value and the batch-file key it came from (what an error about it names)."""
    value: object
    key: str


def as_table(value, source: str, key: str) -> dict:
    if not isinstance(value, dict):
        raise SceneError(f"must be a table, got {value!r}", source, key)
    return value


def check_keys(table: dict, allowed, source: str, where: str, what: str = "key"):
    for key in table:
        if key not in allowed:
            raise SceneError(f"unknown {what}; allowed: {', '.join(sorted(allowed))}", source,
                             f"{where}.{key}" if where else key)


def read_section(cls, table, source: str, where: str):
    """A `[batch]` or `[[runs]]` table (`where`: 'batch', 'runs[1]') as a `cls` of its checked values,
    and the record settings it gives, {name: Setting}."""
    table = as_table(table, source, where)
    own = key_fields(cls)
    check_keys(table, {*own, *RECORD_SETTINGS}, source, where)
    values = {name: value if own[name].metadata["kind"] is None else check_key(cls, name, value, source, f"{where}.{name}")
              for name, value in table.items() if name in own}
    settings = {name: Setting(check_key(RecordSettings, name, value, source, f"{where}.{name}"), f"{where}.{name}")
                for name, value in table.items() if name in RECORD_SETTINGS}
    if "frames" in settings and "seconds" in settings:
        raise SceneError("give frames or seconds, not both", source, f"{where}.seconds")
    return cls(**values), settings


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
    """A parameter value as a short text (run names, contact sheet labels): 0.001, 30, star, [0, 0, -20]."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(display(v) for v in value) + "]"
    return str(value)


def positive_int(text) -> int:
    """An argparse type (and check) for counts such as --jobs."""
    try:
        value = int(text)
    except (TypeError, ValueError):
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text!r} must be >= 1")
    return value
