"""Generated bad input (hypothesis, 650 examples): scene files, --set values, shot lists and
brittleness maps, fed to `shatterbox run` / `record` in-process and to the app's map loading.

Every bad input must end in one line on stderr naming the file and the key, exit code 2, no
traceback and no output file; the app must say so in its panel and keep running. The build is
replaced by a function that fails the test, so every input is refused by the scene and map checks,
before any model is built or Taichi kernel compiled. Odd but valid maps (1x1, 16-bit, CMYK,
palette, animated) must load, with the right hardness.
"""
import contextlib
import copy
import dataclasses
import io
import math
import shutil
import types
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from PIL import Image

from app.commands import cli
from app.commands.batch.spec import toml_value
from sim.scene import SECTIONS
from sim.scene.spec import Shot

# derandomize: the same examples on every run, so the suite cannot pass once and fail the next time
FAST = dict(deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
SCENE_EXAMPLES, CROSS_EXAMPLES, SYNTAX_EXAMPLES, OVERRIDE_EXAMPLES, OVERRIDE_TEXT_EXAMPLES, SHOT_EXAMPLES, MAP_EXAMPLES = \
    200, 50, 40, 150, 60, 80, 70

WALL = {  # a small valid wall scene; every example breaks one thing in it
    "name": "fuzz",
    "wall": {"size_m": [0.2, 0.2, 0.08], "elements": 64, "element_radius_m": 0.017},
    "sim": {"frames": 2},
    "shots": [{"time_s": 0.0, "position_m": [0.0, 0.1, 0.3], "velocity_m_s": [0.0, 0.0, -15.0], "radius_m": 0.08}],
}
ELEMENTS = {  # explicit elements, for the [elements] and [bonds] keys
    "elements": {"radius_m": 0.017, "positions_m": [[0.0, 0.1, 0.0], [0.034, 0.1, 0.0]]},
    "bonds": {"pairs": [[0, 1]], "strength": [1.0]},
    "sim": {"frames": 2},
}
NOT_FUZZED = {("fracture", "map")}  # a path: the map strategies below break it


class ReachedTheBuild(AssertionError):
    """A bad input got past the scene checks to the model build (and would compile kernels)."""


def refuse_build(*args, **kwargs):
    raise ReachedTheBuild("the scene was accepted and the build started")


@pytest.fixture(scope="module", autouse=True)
def no_build():
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr("app.commands.run.build_simulation", refuse_build)
        mp.setattr("app.commands.record.build_simulation", refuse_build)
        yield


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    return tmp_path_factory.mktemp("bad_input")


# --- writing scene files --------------------------------------------------------------------------

def scene_toml(data: dict) -> str:
    """A scene dict as TOML: top-level keys, then [section] tables, then [[shots]] tables."""
    def is_tables(value):
        return isinstance(value, list) and value and all(isinstance(v, dict) for v in value)

    lines = [f"{k} = {toml_value(v)}" for k, v in data.items() if not isinstance(v, dict) and not is_tables(v)]
    for key, value in data.items():
        if isinstance(value, dict):
            lines += [f"[{key}]"] + [f"{k} = {toml_value(v)}" for k, v in value.items()]
    for key, value in data.items():
        for table in value if is_tables(value) else []:
            lines += [f"[[{key}]]"] + [f"{k} = {toml_value(v)}" for k, v in table.items()]
    return "\n".join(lines) + "\n"


def base(section: str) -> dict:
    return copy.deepcopy(ELEMENTS if section in ("elements", "bonds") else WALL)


# --- bad values -----------------------------------------------------------------------------------

words = st.text(alphabet="abcdefghijklmnopqrstuvwxyz_", min_size=1, max_size=12)
huge = st.floats(min_value=1e31, max_value=1.7e308).flatmap(lambda x: st.sampled_from([x, -x]))
tiny = st.floats(min_value=5e-324, max_value=1e-31).flatmap(lambda x: st.sampled_from([x, -x]))
not_finite = st.sampled_from([math.nan, math.inf, -math.inf])
tables = st.dictionaries(words, st.integers(0, 9), min_size=1, max_size=2)
integers = st.integers(-2**63, 2**63 - 1)  # what TOML holds


def kind_of(f) -> str:
    default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
    if isinstance(default, bool):
        return "bool"
    if isinstance(default, int):
        return "int"
    if isinstance(default, float):
        return "float"
    if isinstance(default, str):
        return "str"
    return f.metadata["shape"]


def out_of_range(meta, whole: bool):
    """Values just outside the field's range (draws nothing when the field has none)."""
    options = []
    step = st.integers(1, 10**6) if whole else st.floats(1e-6, 1e6)
    if meta["lo"] is not None:
        options.append(step.map(lambda d: meta["lo"] - d))
        if meta["lo_open"]:
            options.append(st.just(meta["lo"]))
    if meta["hi"] is not None:
        options.append(step.map(lambda d: meta["hi"] + d))
    return options


def bad_value(f):
    """A strategy of values the field must refuse."""
    meta, kind = f.metadata, kind_of(f)
    wrong_types = [words, tables, st.lists(st.integers(0, 3), max_size=3)]
    if kind == "bool":
        return st.one_of(*wrong_types, integers, st.floats(allow_nan=True))
    if kind == "int":
        return st.one_of(*wrong_types, st.booleans(), not_finite,
                         st.floats(0.01, 0.99).map(lambda x: x + 2), *out_of_range(meta, whole=True))
    if kind == "float":
        return st.one_of(*wrong_types, st.booleans(), not_finite, huge, tiny, *out_of_range(meta, whole=False))
    if kind == "str":
        values = [integers, st.floats(allow_nan=False), st.booleans(), tables, st.lists(words, min_size=1, max_size=2)]
        if meta["choices"]:
            values.append(words.filter(lambda w: w not in meta["choices"]))
        return st.one_of(*values)
    number = exact(st.floats(-10, 10))
    entry_bad = st.one_of(not_finite, huge, tiny, words, st.booleans())
    if kind == "vec3":
        return st.one_of(words, number, tables,
                         st.lists(number, min_size=0, max_size=2), st.lists(number, min_size=4, max_size=6),
                         st.lists(st.lists(number, min_size=3, max_size=3), min_size=1, max_size=2),
                         st.tuples(entry_bad, number, number).map(list).flatmap(st.permutations))
    width = 2 if kind == "pairs" else 1 if kind == "scalars" else 3
    good_entry = st.lists(number, min_size=width, max_size=width) if width > 1 else number
    wrong_width = st.lists(number, min_size=1, max_size=5).filter(lambda e: len(e) != width)
    return st.one_of(words, number, tables,
                     st.lists(wrong_width if width > 1 else st.lists(number, min_size=1, max_size=3), min_size=1, max_size=3),
                     st.lists(good_entry, min_size=1, max_size=2).map(lambda es: es + [[math.nan] * width if width > 1 else math.nan]),
                     st.lists(good_entry, min_size=1, max_size=2).map(lambda es: es + [["x"] * width if width > 1 else "x"]))


SECTION_KEYS = {section: {f.name for f in dataclasses.fields(cls)} for section, cls in SECTIONS.items()}
FIELDS = [(section, f) for section, cls in SECTIONS.items() for f in dataclasses.fields(cls)
          if (section, f.name) not in NOT_FUZZED]
FIELDS += [("shots[0]", f) for f in dataclasses.fields(Shot)]


@st.composite
def bad_scene(draw):
    """(scene dict, the key the error must name): one field broken, or an unknown key or section."""
    what = draw(st.sampled_from(["value"] * 8 + ["unknown key", "unknown section", "name", "shots"]))
    if what == "name":
        return dict(base("wall"), name=draw(st.one_of(integers, st.booleans(), tables))), "name"
    if what == "shots":  # not a list of tables
        shots = draw(st.one_of(integers, words, st.lists(integers, min_size=1, max_size=2)))
        return dict(base("wall"), shots=shots), "shots"
    if what == "unknown section":
        data, name = base("wall"), draw(words.filter(lambda w: w not in SECTIONS and w not in ("shots", "name")))
        data[name] = {"x": 1}
        return data, name
    section, f = draw(st.sampled_from(FIELDS))
    data = base(section)
    table = data["shots"][0] if section == "shots[0]" else data.setdefault(section, {})
    if what == "unknown key":
        names = {g.name for g in dataclasses.fields(Shot)} if section == "shots[0]" else SECTION_KEYS[section]
        key = draw(words.filter(lambda w: w not in names))
        table[key] = draw(st.integers(0, 5))
        return data, f"{section}.{key}"
    table[f.name] = draw(bad_value(f))
    return data, f"{section}.{f.name}"


# --- running the command line in-process ----------------------------------------------------------

def exact(strategy):
    """Numbers rounded to a micrometre: no accidental value under the engine's smallest magnitude."""
    return strategy.map(lambda x: round(x, 6))


def shatterbox(*argv) -> tuple[int, str]:
    """`shatterbox ARGV` in this process: (exit code, stderr)."""
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        try:
            code = cli.main([str(a) for a in argv])
        except SystemExit as exc:
            code = exc.code
    return code, err.getvalue()


def command(folder: Path, scene: Path, which: str) -> tuple[list, list]:
    """The argv of `run` (every output file asked for) or `record`, and the paths it must not write
    (removed first, so each example answers for itself)."""
    for stale in ("out", "video"):
        shutil.rmtree(folder / stale, ignore_errors=True)
    if which == "run":
        outs = [folder / "out" / name for name in ("summary.json", "state.npz", "trajectory.npz")]
        return ["run", scene, "--quiet", "--summary", outs[0], "--state", outs[1], "--trajectory", outs[2]], outs
    outs = [folder / "video" / "clip.mp4", folder / "video" / "clip.json"]
    return ["record", scene, "--quiet", "--out", outs[0]], outs + [outs[0].parent]


def assert_refused(code: int, stderr: str, outs: list, *names):
    assert code == 2, stderr
    assert "Traceback" not in stderr
    lines = stderr.strip().splitlines()
    assert len(lines) == 1, stderr
    assert lines[0].startswith("shatterbox: error: "), stderr
    for name in names:
        assert str(name) in lines[0], (name, stderr)
    for path in outs:
        assert not path.exists(), path


def assert_scene_refused(folder: Path, which: str, data, *names, extra=(), name_the_file=True):
    """Write the scene (a dict, or TOML text), run `which` on it (then `extra` arguments) and check
    it is refused naming the scene file (unless told otherwise) and `names`."""
    scene = folder / f"{which}_scene.toml"
    scene.write_text(data if isinstance(data, str) else scene_toml(data), encoding="utf-8")
    argv, outs = command(folder, scene, which)
    names = [scene] * name_the_file + [str(n).format(scene=scene) for n in names]
    assert_refused(*shatterbox(*argv, *extra), outs, *names)


@st.composite
def inconsistent_scene(draw):
    """(scene dict, key): values each in range that do not go together."""
    data = base("wall")
    number = exact(st.floats(-2.0, 2.0))
    point = st.lists(number, min_size=3, max_size=3)
    what = draw(st.sampled_from(["camera at its target", "camera up zero", "camera up along the view",
                                 "coincident elements", "pair out of range", "radius too big", "too many shots",
                                 "binary without map", "debris sizes"]))
    if what.startswith("camera"):
        position, lookat = draw(point), draw(point)
        up = draw(point)
        if what == "camera at its target":
            lookat = list(position)
        elif what == "camera up zero":
            assume(position != lookat)
            up = [0.0, 0.0, 0.0]
        else:
            assume(position != lookat)
            up = (np.subtract(lookat, position) * draw(st.sampled_from([-2.0, 0.5, 3.0]))).tolist()
        data["camera"] = {"framing": "manual", "position_m": position, "lookat_m": lookat, "up": up}
        return data, "camera.lookat_m" if what == "camera at its target" else "camera.up"
    if what == "coincident elements":
        data = base("elements")
        data["elements"]["positions_m"].append(list(data["elements"]["positions_m"][draw(st.integers(0, 1))]))
        return data, "elements.positions_m[2]"
    if what == "pair out of range":
        data = base("elements")
        data["bonds"]["pairs"] = [draw(st.sampled_from([[0, 2], [1, 1], [-1, 0], [0, 99]]))]
        return data, "bonds.pairs"
    if what == "radius too big":
        data["wall"]["element_radius_m"] = draw(st.floats(0.041, 1.0))  # the wall is 0.08 m deep
        return data, "wall.element_radius_m"
    if what == "too many shots":
        data["sim"]["max_balls"] = 1
        data["shots"].append(dict(data["shots"][0], time_s=0.5))
        return data, "sim.max_balls"
    if what == "binary without map":
        data["fracture"] = {"strategy": "binary"}
        return data, "fracture.strategy"
    data["debris"] = {"characteristic_size_fraction": 0.1, "min_size_fraction": draw(st.floats(0.11, 1.0))}
    return data, "debris.min_size_fraction"


@settings(max_examples=CROSS_EXAMPLES, **FAST)
@given(case=inconsistent_scene(), which=st.sampled_from(["run", "record"]))
def test_values_that_do_not_go_together_are_refused(folder, case, which):
    assert_scene_refused(folder, which, *case)


@settings(max_examples=SCENE_EXAMPLES, **FAST)
@given(case=bad_scene(), which=st.sampled_from(["run", "record"]))
def test_a_bad_scene_file_is_refused_naming_the_file_and_key(folder, case, which):
    assert_scene_refused(folder, which, *case)


@settings(max_examples=SYNTAX_EXAMPLES, **FAST)
@given(garbage=st.sampled_from(["= 3", "[sim", "frames = ", "x = [1, 2", 'x = "open', "sim.frames = 2\nsim.frames = 3",
                                "[wall]", "\x00", "a = 1 2"]),
       line=st.integers(0, 12), which=st.sampled_from(["run", "record"]))
def test_a_scene_file_that_is_not_toml_is_refused_naming_the_file(folder, garbage, line, which):
    lines = scene_toml(base("wall")).splitlines()
    lines.insert(min(line, len(lines)), garbage)
    assert_scene_refused(folder, which, "\n".join(lines) + "\n", "not valid TOML")


# override texts that cannot be applied at all, and what the message must name
BAD_OVERRIDES = st.one_of(
    words.map(lambda w: (w, ["--set", "section.key=value"])),                      # no '='
    st.integers(1, 99).map(lambda i: (f"shots[{i}].radius_m=0.1", ["--set", f"shots[{i}].radius_m", f"no shot {i}"])),
    words.map(lambda w: (f"shots[{w}].radius_m=0.1", ["--set", f"shots[{w}]", "whole number"])),
    st.sampled_from(list(SECTIONS)).map(lambda s: (f"{s}=3", ["{scene}", s, "must be a table"])),
    st.sampled_from(["sim.frames", "wall.elements"]).map(lambda k: (f"{k}.x=1", ["--set", k.split(".")[1], "not a section"])),
    st.tuples(st.sampled_from(list(SECTIONS)), words).filter(lambda sk: sk[1] not in SECTION_KEYS[sk[0]]).map(
        lambda sk: (f"{sk[0]}.{sk[1]}=1", ["{scene}", f"{sk[0]}.{sk[1]}: unknown key"])),
    words.filter(lambda w: w not in SECTIONS and w not in ("shots", "name")).map(
        lambda w: (f"{w}.x=1", ["{scene}", f"{w}: unknown section"])),
)


@settings(max_examples=OVERRIDE_TEXT_EXAMPLES, **FAST)
@given(case=BAD_OVERRIDES, which=st.sampled_from(["run", "record"]))
def test_an_override_that_cannot_apply_is_refused(folder, case, which):
    text, names = case
    assert_scene_refused(folder, which, base("wall"), *names, extra=["--set", text], name_the_file=False)


@settings(max_examples=OVERRIDE_EXAMPLES, **FAST)
@given(field=st.sampled_from(FIELDS), data=st.data(), which=st.sampled_from(["run", "record"]))
def test_a_bad_set_value_is_refused_naming_the_file_and_key(folder, field, data, which):
    section, f = field
    key = f"{section}.{f.name}"
    value = data.draw(bad_value(f))
    assert_scene_refused(folder, which, base(section), key, extra=["--set", f"{key}={toml_value(value)}"])


# --- shot lists -----------------------------------------------------------------------------------

WALL_LO, WALL_HI = np.array([-0.1, 0.0, -0.04]), np.array([0.1, 0.2, 0.04])  # WALL's box


@st.composite
def bad_shots(draw):
    """(shots, the key the error must name): a ball in the wall, two at once that overlap, or a
    radius that is no radius."""
    radius = draw(exact(st.floats(0.005, 0.2)))
    clear = [0.0, 0.1, float(WALL_HI[2]) + radius + 0.5]
    shot = {"time_s": draw(exact(st.floats(0.0, 1.0))), "position_m": clear, "velocity_m_s": [0.0, 0.0, -15.0],
            "radius_m": radius}
    others = [dict(shot, time_s=shot["time_s"] + 1.0 + i, position_m=[0.0, 0.1, 1.0 + i]) for i in range(draw(st.integers(0, 2)))]
    index = draw(st.integers(0, len(others)))
    what = draw(st.sampled_from(["in the wall", "overlapping", "radius"]))
    if what == "in the wall":  # the centre in the box, or in front of a face by less than the radius
        point = [draw(exact(st.floats(float(lo), float(hi)))) for lo, hi in zip(WALL_LO, WALL_HI)]
        if draw(st.booleans()):
            axis, depth = draw(st.integers(0, 2)), draw(st.floats(0.01, 0.99)) * radius
            point[axis] = round(float(draw(st.sampled_from([WALL_LO[axis] - depth, WALL_HI[axis] + depth]))), 6)
        bad = dict(shot, position_m=point)
        key = "position_m"
    elif what == "overlapping":
        offset = np.array(draw(st.lists(exact(st.floats(-1, 1)), min_size=3, max_size=3)))
        norm = float(np.linalg.norm(offset)) or 1.0
        second_radius = draw(exact(st.floats(0.005, 0.2)))
        gap = draw(st.floats(0.0, 0.99)) * (radius + second_radius)  # at most 0.4 m: still in front of the wall
        bad = dict(shot, radius_m=second_radius, position_m=[round(float(x), 6) for x in np.array(clear) + offset / norm * gap])
        others.insert(0, shot)
        index = 1 + min(index, len(others) - 1)
        others.insert(index, bad)
        return others, f"shots[{index}].position_m"
    else:
        bad = dict(shot, radius_m=draw(st.one_of(st.just(0.0), st.floats(-10.0, -1e-9), not_finite)))
        key = "radius_m"
    others.insert(index, bad)
    return others, f"shots[{index}].{key}"


@settings(max_examples=SHOT_EXAMPLES, **FAST)
@given(case=bad_shots(), which=st.sampled_from(["run", "record"]))
def test_a_bad_shot_list_is_refused_naming_the_shot(folder, case, which):
    shots, key = case
    assert_scene_refused(folder, which, dict(base("wall"), shots=shots), key)


# --- brittleness maps -----------------------------------------------------------------------------

def png_of(array) -> bytes:
    buffer = io.BytesIO()
    Image.fromarray(array).save(buffer, format="PNG")
    return buffer.getvalue()


GOOD_PNG = png_of(np.tile(np.linspace(0, 255, 48, dtype=np.uint8), (32, 1)))


@pytest.fixture(scope="module")
def bomb(folder) -> Path:
    """A 9000 x 9000 1-bit PNG: a 10 kB file whose 81 million pixels are over the loader's limit."""
    path = folder / "bomb.png"
    Image.new("1", (9000, 9000), 1).save(path, optimize=True)
    return path


@st.composite
def bad_map(draw):
    """(bytes of a file named .png, or 'bomb' / 'folder' / 'missing')."""
    what = draw(st.sampled_from(["truncated", "text", "empty", "garbage after the signature", "bomb", "folder",
                                 "missing", "corrupt pixels", "name too long", "quotes in the name", "under a file"]))
    if what in ("name too long", "quotes in the name", "under a file"):
        return what
    if what == "truncated":
        return GOOD_PNG[:draw(st.integers(1, len(GOOD_PNG) - 13))]  # the last 12 bytes are IEND only
    if what == "text":
        return draw(st.text(min_size=1, max_size=200)).encode("utf-8")
    if what == "empty":
        return b""
    if what == "garbage after the signature":
        return GOOD_PNG[:8] + draw(st.binary(min_size=1, max_size=200))
    if what == "corrupt pixels":  # the header stands, the compressed pixel data is scrambled
        start = GOOD_PNG.index(b"IDAT") + 4
        data = bytearray(GOOD_PNG)
        for i in draw(st.lists(st.integers(start, start + 40), min_size=4, max_size=12, unique=True)):
            data[i] ^= 0xA5
        return bytes(data)
    return what


def map_path(folder: Path, case, bomb: Path) -> Path:
    if case == "bomb":
        return bomb
    if case == "missing":
        return folder / "no_such_map.png"
    if case == "name too long":  # the system refuses to look it up (ENAMETOOLONG)
        return folder / ("m" * 5000 + ".png")
    if case == "quotes in the name":  # must survive --map's way into a TOML override
        return folder / 'a "quoted" \\ map.png'
    if case == "under a file":
        (folder / "plain_file").write_text("x")
        return folder / "plain_file" / "map.png"
    path = folder / ("map_folder.png" if case == "folder" else "map.png")
    if case == "folder":
        path.mkdir(exist_ok=True)
    else:
        path.write_bytes(case)
    return path


def sandbox_stub():
    """What the app's `Sandbox.load_map` touches, without a window or a simulation: a bad map must
    end in a message before anything is regrouped."""
    messages = []
    stub = types.SimpleNamespace(
        sim=types.SimpleNamespace(model=types.SimpleNamespace(box_lo=WALL_LO, box_hi=WALL_HI)),
        messages=messages, controls=types.SimpleNamespace(color_mode="material"),
        say=lambda text, error=False: messages.append(types.SimpleNamespace(text=text, error=error)),
        regroup=refuse_build)
    return stub


def corrupt_png_still_decodes(data) -> bool:
    """Scrambled pixel bytes can still inflate to a (wrong but complete) image: no error is owed."""
    try:
        with Image.open(io.BytesIO(data)) as im:
            im.load()
        return True
    except Exception:  # noqa: BLE001
        return False


@settings(max_examples=MAP_EXAMPLES, **FAST)
@given(case=bad_map(), how=st.sampled_from(["--map", "scene key"]))
def test_a_bad_map_is_refused_by_the_command_line_and_the_app(folder, bomb, case, how):
    from app.sandbox.sandbox import Sandbox

    assume(not (isinstance(case, bytes) and case.startswith(GOOD_PNG[:8]) and corrupt_png_still_decodes(case)))
    path = map_path(folder, case, bomb)
    scene = folder / "mapped.toml"
    data = base("wall")
    if how == "scene key":
        data["fracture"] = {"strategy": "hierarchical", "map": str(path)}
    scene.write_text(scene_toml(data), encoding="utf-8")
    argv, outs = command(folder, scene, "run")
    argv += ["--map", path] if how == "--map" else []
    assert_refused(*shatterbox(*argv), outs, f"{scene}: fracture.map: {path}: ")

    stub = sandbox_stub()
    assert Sandbox.load_map(stub, path) is False
    assert len(stub.messages) == 1 and stub.messages[0].error
    assert str(path) in stub.messages[0].text and "\n" not in stub.messages[0].text
    assert stub.controls.color_mode == "material"  # nothing changed


def odd_maps(folder: Path) -> dict:
    """Odd but valid maps, and the hardness each must give (black = 1, white = 0)."""
    quadrants = np.full((8, 8), 255, np.uint8)
    quadrants[:4, :4] = 0
    hard = (quadrants == 0).astype(np.float32)
    paths = {}
    Image.fromarray(np.zeros((1, 1), np.uint8)).save(paths.setdefault("1x1", folder / "one.png"))
    Image.fromarray(quadrants.astype(np.uint16) * 257).save(paths.setdefault("16-bit", folder / "sixteen.png"))
    Image.fromarray(quadrants).convert("CMYK").save(paths.setdefault("CMYK", folder / "cmyk.jpg"), quality=100)
    Image.fromarray(quadrants).convert("P").save(paths.setdefault("palette", folder / "palette.png"))
    frames = [Image.fromarray(quadrants), Image.fromarray(255 - quadrants)]  # only the first frame counts
    frames[0].save(paths.setdefault("animated", folder / "animated.gif"), save_all=True, append_images=frames[1:])
    expected = {name: hard for name in paths}
    expected["1x1"] = np.ones((1, 1), np.float32)
    return {name: (paths[name], expected[name]) for name in paths}


@pytest.mark.parametrize("name", ["1x1", "16-bit", "CMYK", "palette", "animated"])
def test_odd_but_valid_maps_load_in_the_scene_and_the_app(folder, name):
    from app.sandbox.sandbox import Sandbox
    from sim.scene.brittleness import load_scene_map
    from sim.scene.file import load_scene

    path, expected = odd_maps(folder)[name]
    scene = folder / "odd.toml"
    scene.write_text(scene_toml(dict(base("wall"), fracture={"strategy": "hierarchical", "map": str(path)})))
    loaded = load_scene_map(load_scene(scene).fracture)
    np.testing.assert_allclose(loaded.hardness, expected, atol=0.02)  # JPEG: within its rounding
    stub = sandbox_stub()
    with pytest.raises(ReachedTheBuild):  # accepted: it goes on to regroup the wall
        Sandbox.load_map(stub, path)
    np.testing.assert_allclose(stub.canvas.hardness[:1, :1], expected[:1, :1], atol=0.02)
    assert stub.messages == []
