"""TOML scene files -> Scene, rejecting unknown keys and bad values with the key named.

A scene file has the sections of `sim.scene.SECTIONS` plus `[[shots]]` tables and an optional
top-level `name`. `--set section.key=value` overrides are applied to the parsed TOML before
validation, so they get exactly the same checks. See docs/scenes.md.
"""
from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from sim.scene.spec import SECTIONS, Scene, SceneError, Shot, check_value, parse_number, validate_scene

TOP_LEVEL = {"name"}


def parse_override(text: str) -> tuple[list[str], object]:
    """'material.bond_break_strain=0.02' -> (['material', 'bond_break_strain'], 0.02). Values are TOML."""
    if "=" not in text:
        raise SceneError(f"override {text!r} must look like section.key=value", "--set")
    key, raw = text.split("=", 1)
    key = key.strip()
    try:
        value = tomllib.loads(f"v = {raw.strip()}", parse_float=parse_number)["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()  # a bare word is a string: --set sim.arch=vulkan
    return key.split("."), value


def apply_overrides(data: dict, overrides: list[str]) -> dict:
    for text in overrides or []:
        path, value = parse_override(text)
        node = data
        for part in path[:-1]:
            if part.startswith("shots[") and part.endswith("]"):
                shots = node.setdefault("shots", [])
                if not isinstance(shots, list):
                    raise SceneError("shots must be a list of [[shots]] tables", "--set", ".".join(path))
                try:
                    index = int(part[6:-1])
                except ValueError:
                    raise SceneError(f"{part!r}: a shot index must be a whole number", "--set", ".".join(path)) from None
                if not 0 <= index < len(shots):
                    raise SceneError(f"there is no shot {index} (the scene has {len(shots)})", "--set", ".".join(path))
                node = shots[index]
            else:
                node = node.setdefault(part, {})
                if not isinstance(node, dict):
                    raise SceneError("is not a section", "--set", part)
        node[path[-1]] = value
    return data


def _build_spec(cls, table, source: str, section: str):
    if not isinstance(table, dict):
        raise SceneError(f"must be a table, got {table!r}", source, section)
    names = {f.name for f in dataclasses.fields(cls)}
    for key in table:
        if key not in names:
            raise SceneError(f"unknown key; allowed keys: {', '.join(sorted(names))}", source, f"{section}.{key}")
    return cls(**{k: check_value(cls, k, v, source, f"{section}.{k}") for k, v in table.items()})


def scene_from_dict(data: dict, source: str = "<scene>") -> Scene:
    allowed = set(SECTIONS) | {"shots"} | TOP_LEVEL
    for key in data:
        if key not in allowed:
            raise SceneError(f"unknown section; allowed: {', '.join(sorted(allowed))}", source, key)
    specs = {name: _build_spec(cls, data[name], source, name) for name, cls in SECTIONS.items() if name in data}
    shots_data = data.get("shots", [])
    if not isinstance(shots_data, list):
        raise SceneError("must be a list of [[shots]] tables", source, "shots")
    shots = [_build_spec(Shot, s, source, f"shots[{i}]") for i, s in enumerate(shots_data)]
    name = data.get("name", Path(source).stem if source != "<scene>" else "scene")
    if not isinstance(name, str):
        raise SceneError("must be a string", source, "name")
    scene = Scene(shots=shots, name=name, source_dir=str(Path(source).parent) if source != "<scene>" else None,
                  source_file=source if source != "<scene>" else None, **specs)
    if "elements" in specs and "wall" not in specs:
        scene.wall = None
    return validate_scene(scene, source)


def read_toml(path) -> dict:
    """A TOML file as a dict; SceneError naming the file when it is missing, unreadable or not TOML."""
    source = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SceneError("file not found", source) from None
    except (OSError, ValueError) as exc:  # ValueError: undecodable bytes, a NUL in the path
        raise SceneError(f"cannot read: {exc}", source) from None
    try:
        return tomllib.loads(text, parse_float=parse_number)
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(f"not valid TOML: {exc}", source) from None


def load_scene(path, overrides: list[str] | None = None) -> Scene:
    """Read a TOML scene file; raises SceneError naming the file and key on any problem."""
    path = Path(path)
    source = str(path)
    data = apply_overrides(read_toml(path), overrides or [])
    scene = scene_from_dict(data, source)
    if scene.fracture.map:  # a bad map is a bad scene: report it now, naming the key
        from sim.scene.brittleness import MapError
        from sim.scene.brittleness import load_scene_map
        try:
            load_scene_map(scene.fracture, Path(scene.source_dir))
        except MapError as exc:
            raise SceneError(str(exc), source, "fracture.map") from None
    return scene
