"""Scene files and the Python scene API: loading, validation errors, `--set` overrides.

Pure Python: nothing here initialises Taichi or runs a kernel.
"""
import math
import re
from pathlib import Path

import pytest
from conftest import ROOT, SCENES

import sim
from sim.scene import ElementsSpec, MaterialSpec, Scene, SceneError, Shot, SimSpec, WallSpec, validate_scene
from sim.scene.file import load_scene, parse_override, scene_from_dict

DEFAULT = ROOT / "scenes" / "default.toml"

# a small, valid wall scene that the error tests below modify one thing at a time
BASE = """\
name = "base"

[wall]
size_m = [0.2, 0.2, 0.08]
elements = 64
element_radius_m = 0.017

[material]
bond_break_strain = 0.01

[sim]
frames = 2

[[shots]]
time_s = 0.0
position_m = [0.0, 0.1, 0.2]
velocity_m_s = [0.0, 0.0, -15.0]

[[shots]]
time_s = 0.1
"""

TWO_ELEMENTS = """\
[elements]
radius_m = 0.017
positions_m = [[0.0, 0.0, 0.0], [0.04, 0.0, 0.0]]
"""


def write(tmp_path: Path, text: str, name: str = "scene.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def replace_line(text: str, old: str, new: str) -> str:
    assert old in text, f"{old!r} not in the base scene"
    return text.replace(old, new, 1)


def expect_error(path: Path, key: str, *fragments: str, overrides=None) -> SceneError:
    """load_scene(path) raises SceneError naming the file and `key` and containing `fragments`."""
    with pytest.raises(SceneError) as info:
        load_scene(path, overrides)
    err = info.value
    msg = str(err)
    assert str(path) in msg, msg
    assert err.source == str(path)
    if key:
        assert err.key == key, msg
        assert f"{path}: {key}: " in msg, msg
    for fragment in fragments:
        assert fragment in msg, f"{fragment!r} not in {msg!r}"
    return err


# --- valid scenes ---------------------------------------------------------------------------------

def test_base_scene_is_valid(tmp_path):
    scene = load_scene(write(tmp_path, BASE))
    assert scene.name == "base"
    assert scene.wall.elements == 64
    assert scene.wall.size_m == (0.2, 0.2, 0.08)
    assert len(scene.shots) == 2
    assert scene.shots[1].time_s == 0.1
    assert scene.shots[1].position_m == Shot().position_m  # unspecified keys keep their defaults


def test_default_scene_has_the_papers_values():
    scene = load_scene(DEFAULT)
    assert scene.name == "default"
    assert scene.elements is None
    w = scene.wall
    assert w.size_m == (1.0, 1.0, 0.08)
    assert all(isinstance(v, float) for v in w.size_m)
    assert w.elements == 2048 and isinstance(w.elements, int)
    assert w.element_radius_m == 0.017
    assert len(scene.shots) == 3
    assert [s.time_s for s in scene.shots] == [0.05, 0.45, 0.85]
    assert scene.shots[0].position_m == (-0.2, 0.65, 0.3)
    assert all(s.velocity_m_s == (0.0, 0.0, -15.0) for s in scene.shots)
    assert all(s.radius_m == 0.08 for s in scene.shots)
    assert scene.sim.frames == 90
    assert scene.sim.frame_rate_hz == 60.0
    assert scene.sim.seed == 1
    # the time step is automatic: resolved from the built wall's stability bound (tests/test_stability.py)
    assert scene.sim.dt_s == 0.0 and scene.sim.dt_bound_fraction == 1.0
    with pytest.raises(ValueError, match="automatic"):
        scene.steps_per_frame


def test_a_requested_dt_is_rounded_down_to_whole_steps_per_frame():
    scene = load_scene(DEFAULT, ["sim.dt_s=2.5e-5"])
    assert scene.steps_per_frame == math.ceil((1 / 60) / 2.5e-5)
    assert scene.dt <= scene.sim.dt_s
    assert scene.dt * scene.steps_per_frame == pytest.approx(1 / 60, rel=1e-12)


def test_default_scene_equals_the_dataclass_defaults():
    """The paper's values are also the Python API's defaults."""
    w = Scene().wall
    assert (w.size_m, w.elements, w.element_radius_m) == ((1.0, 1.0, 0.08), 2048, 0.017)


def test_falling_sphere_scene():
    scene = load_scene(SCENES / "falling_sphere.toml")
    assert scene.name == "falling_sphere"
    assert scene.wall is None
    assert scene.elements.positions_m == ((0.0, 2.0, 0.0),)
    assert scene.elements.radius_m == 0.017
    assert scene.floor.enabled is False
    assert scene.sim.precision == "f64"
    assert scene.shots == []
    assert scene.steps_per_frame == 10
    assert scene.dt == pytest.approx(1e-3)


def test_two_bonded_scene():
    scene = load_scene(SCENES / "two_bonded.toml")
    assert scene.wall is None
    assert scene.elements.positions_m == ((0.0, 0.0, 0.0), (0.04, 0.0, 0.0))
    assert scene.elements.velocities_m_s == ((-0.1, 0.0, 0.0), (0.1, 0.0, 0.0))
    assert scene.bonds.pairs == ((0.0, 1.0),)
    assert scene.material.bond_damping_n_s_m == 0.0
    assert scene.material.bond_break_strain == 1.0
    assert scene.sim.gravity_m_s2 == (0.0, 0.0, 0.0)
    assert scene.steps_per_frame == 10


def test_two_colliding_scene():
    scene = load_scene(SCENES / "two_colliding.toml")
    assert scene.wall is None
    assert len(scene.elements.positions_m) == 2
    assert scene.elements.velocities_m_s == ((0.5, 0.0, 0.0), (-0.5, 0.0, 0.0))
    assert scene.bonds.pairs == ()
    assert scene.floor.enabled is False
    assert scene.steps_per_frame == 100


@pytest.mark.parametrize("path", sorted(SCENES.glob("*.toml")) + [DEFAULT], ids=lambda p: p.name)
def test_every_shipped_scene_loads(path):
    scene = load_scene(path)
    assert isinstance(scene, Scene)
    assert (scene.wall is None) != (scene.elements is None)
    assert scene.name == path.stem


def test_name_defaults_to_the_file_stem(tmp_path):
    scene = load_scene(write(tmp_path, TWO_ELEMENTS, "my_pair.toml"))
    assert scene.name == "my_pair"
    assert scene.wall is None


def test_scene_from_dict_validates_like_a_file():
    scene = scene_from_dict({"elements": {"positions_m": [[0, 0, 0]]}})
    assert scene.elements.positions_m == ((0.0, 0.0, 0.0),)
    with pytest.raises(SceneError, match=r"^mem\.toml: sim\.dt_s: .*must be >= 0"):
        scene_from_dict({"sim": {"dt_s": -1.0}}, "mem.toml")


# --- scene-file errors ----------------------------------------------------------------------------

def test_unknown_section(tmp_path):
    path = write(tmp_path, BASE + "\n[wal]\nelements = 3\n")
    expect_error(path, "wal", "unknown section", "wall", "shots")


def test_unknown_top_level_key(tmp_path):
    path = write(tmp_path, "title = 'x'\n" + BASE)
    expect_error(path, "title", "unknown section")


def test_unknown_key_in_a_section(tmp_path):
    path = write(tmp_path, replace_line(BASE, "bond_break_strain = 0.01", "bond_brake_strain = 0.01"))
    err = expect_error(path, "material.bond_brake_strain", "unknown key")
    assert "bond_break_strain" in str(err)  # lists the allowed keys


def test_unknown_key_in_a_shot(tmp_path):
    path = write(tmp_path, BASE + "speed = 3.0\n")  # lands in the last [[shots]] table
    err = expect_error(path, "shots[1].speed", "unknown key")
    assert "velocity_m_s" in str(err)


def test_string_for_a_number(tmp_path):
    path = write(tmp_path, replace_line(BASE, "bond_break_strain = 0.01", 'bond_break_strain = "0.01"'))
    expect_error(path, "material.bond_break_strain", "expected a number", "'0.01'")


def test_string_for_a_whole_number(tmp_path):
    path = write(tmp_path, replace_line(BASE, "elements = 64", 'elements = "64"'))
    expect_error(path, "wall.elements", "expected a whole number")


def test_fraction_for_a_whole_number(tmp_path):
    path = write(tmp_path, replace_line(BASE, "frames = 2", "frames = 2.5"))
    expect_error(path, "sim.frames", "expected a whole number", "2.5")


def test_number_for_a_bool(tmp_path):
    path = write(tmp_path, BASE.replace("[sim]", "[floor]\nenabled = 1\n\n[sim]"))
    expect_error(path, "floor.enabled", "expected true or false", "1")


def test_bool_for_a_number(tmp_path):
    path = write(tmp_path, replace_line(BASE, "element_radius_m = 0.017", "element_radius_m = true"))
    expect_error(path, "wall.element_radius_m", "expected a number")


def test_number_for_a_string(tmp_path):
    path = write(tmp_path, BASE.replace("frames = 2", 'frames = 2\narch = 3'))
    expect_error(path, "sim.arch", "expected a string")


def test_negative_radius(tmp_path):
    path = write(tmp_path, replace_line(BASE, "element_radius_m = 0.017", "element_radius_m = -0.017"))
    expect_error(path, "wall.element_radius_m", "out of range", "must be > 0.0 m", "-0.017")


def test_negative_shot_radius(tmp_path):
    path = write(tmp_path, BASE + "radius_m = -0.08\n")
    expect_error(path, "shots[1].radius_m", "out of range", "must be > 0.0 m")


def test_negative_explicit_element_radius(tmp_path):
    path = write(tmp_path, replace_line(TWO_ELEMENTS, "radius_m = 0.017", "radius_m = -1.0"))
    expect_error(path, "elements.radius_m", "out of range", "must be > 0.0 m")


def test_negative_dt(tmp_path):
    path = write(tmp_path, BASE.replace("frames = 2", "frames = 2\ndt_s = -1e-5"))
    expect_error(path, "sim.dt_s", "out of range", "must be >= 0.0 s")


def test_zero_elements(tmp_path):
    path = write(tmp_path, replace_line(BASE, "elements = 64", "elements = 0"))
    expect_error(path, "wall.elements", "out of range", "must be >= 1", "<= 5000000")


def test_too_many_elements(tmp_path):
    path = write(tmp_path, replace_line(BASE, "elements = 64", "elements = 5000001"))
    expect_error(path, "wall.elements", "out of range", "must be <= 5000000")


def test_negative_frames(tmp_path):
    path = write(tmp_path, replace_line(BASE, "frames = 2", "frames = -1"))
    expect_error(path, "sim.frames", "out of range", "must be >= 0")


def test_bad_choice(tmp_path):
    path = write(tmp_path, BASE.replace("frames = 2", 'frames = 2\narch = "tpu"'))
    err = expect_error(path, "sim.arch", "'tpu'", "is not one of")
    for choice in ("cpu", "gpu", "cuda", "vulkan", "metal"):
        assert repr(choice) in str(err)


def test_bad_precision_choice(tmp_path):
    path = write(tmp_path, BASE.replace("frames = 2", 'frames = 2\nprecision = "f16"'))
    expect_error(path, "sim.precision", "'f16'", "'f32'", "'f64'")


@pytest.mark.parametrize("value", ["[0.2, 0.2]", "[0.2, 0.2, 0.08, 1.0]", "[]", "0.2", "[[0.2, 0.2, 0.08]]"])
def test_vector_of_the_wrong_length(tmp_path, value):
    path = write(tmp_path, replace_line(BASE, "size_m = [0.2, 0.2, 0.08]", f"size_m = {value}"))
    expect_error(path, "wall.size_m", "expected")


def test_shot_vector_of_the_wrong_length(tmp_path):
    path = write(tmp_path, replace_line(BASE, "velocity_m_s = [0.0, 0.0, -15.0]", "velocity_m_s = [0.0, -15.0]"))
    expect_error(path, "shots[0].velocity_m_s", "expected 3 numbers")


def test_vector_of_strings(tmp_path):
    path = write(tmp_path, replace_line(BASE, "position_m = [0.0, 0.1, 0.2]", 'position_m = ["a", "b", "c"]'))
    expect_error(path, "shots[0].position_m", "expected a list of numbers")


def test_vector_entry_out_of_range(tmp_path):
    path = write(tmp_path, replace_line(BASE, "size_m = [0.2, 0.2, 0.08]", "size_m = [0.2, 0.0, 0.08]"))
    expect_error(path, "wall.size_m", "must be > 0.0 m")


def test_positions_must_be_a_list_of_vectors(tmp_path):
    path = write(tmp_path, "[elements]\npositions_m = [[0.0, 0.0], [1.0, 0.0]]\n")
    expect_error(path, "elements.positions_m", "[x, y, z]")


def test_both_wall_and_elements(tmp_path):
    path = write(tmp_path, BASE + "\n" + TWO_ELEMENTS)
    expect_error(path, "elements", "either [wall] or [elements]")


def test_elements_without_positions(tmp_path):
    path = write(tmp_path, "[elements]\nradius_m = 0.017\n")
    expect_error(path, "elements.positions_m", "at least one")


@pytest.mark.parametrize("pair", ["[0, 2]", "[0, -1]", "[1, 1]", "[0, 0.5]"])
def test_bond_pair_naming_a_missing_element(tmp_path, pair):
    path = write(tmp_path, TWO_ELEMENTS + f"\n[bonds]\npairs = [{pair}]\n")
    expect_error(path, "bonds.pairs", "0..1")


def test_bond_pair_beyond_the_wall_elements(tmp_path):
    path = write(tmp_path, BASE + "\n[bonds]\npairs = [[0, 64]]\n")
    expect_error(path, "bonds.pairs", "0..63")


def test_valid_bond_pair(tmp_path):
    scene = load_scene(write(tmp_path, TWO_ELEMENTS + "\n[bonds]\npairs = [[1, 0]]\nstrength = [2.0]\n"))
    assert scene.bonds.pairs == ((1.0, 0.0),)
    assert scene.bonds.strength == (2.0,)


def test_bond_pairs_must_be_pairs(tmp_path):
    path = write(tmp_path, TWO_ELEMENTS + "\n[bonds]\npairs = [[0, 1, 1]]\n")
    expect_error(path, "bonds.pairs", "[i, j]")


def test_bond_strength_count_must_match_pairs(tmp_path):
    path = write(tmp_path, TWO_ELEMENTS + "\n[bonds]\npairs = [[0, 1]]\nstrength = [1.0, 2.0]\n")
    expect_error(path, "bonds.strength", "2 entries", "1 pairs")


def test_bond_strength_must_be_positive(tmp_path):
    path = write(tmp_path, TWO_ELEMENTS + "\n[bonds]\npairs = [[0, 1]]\nstrength = [0.0]\n")
    expect_error(path, "bonds.strength", "> 0.0")


def test_velocities_count_not_matching_positions(tmp_path):
    path = write(tmp_path, TWO_ELEMENTS + "velocities_m_s = [[1.0, 0.0, 0.0]]\n")
    expect_error(path, "elements.velocities_m_s", "1 entries", "2 elements")


def test_angular_velocities_count_not_matching_positions(tmp_path):
    path = write(tmp_path, TWO_ELEMENTS + "angular_velocities_rad_s = [[0, 0, 1], [0, 0, 1], [0, 0, 1]]\n")
    expect_error(path, "elements.angular_velocities_rad_s", "3 entries", "2 elements")


def test_more_shots_than_ball_slots(tmp_path):
    path = write(tmp_path, BASE.replace("frames = 2", "frames = 2\nmax_balls = 1"))
    expect_error(path, "sim.max_balls", "2 shots")


def test_elements_too_big_for_the_wall(tmp_path):
    path = write(tmp_path, replace_line(BASE, "element_radius_m = 0.017", "element_radius_m = 0.05"))
    expect_error(path, "wall.element_radius_m", "does not fit")


def test_section_that_is_not_a_table(tmp_path):
    path = write(tmp_path, "sim = 3\n")
    expect_error(path, "sim", "must be a table")


def test_shots_that_are_not_tables(tmp_path):
    path = write(tmp_path, "shots = [1, 2]\n")
    expect_error(path, "shots[0]", "must be a table")


def test_name_must_be_a_string(tmp_path):
    path = write(tmp_path, "name = 3\n")
    expect_error(path, "name", "must be a string")


def test_invalid_toml(tmp_path):
    path = write(tmp_path, BASE + "\n[sim\nframes = 3\n")
    err = expect_error(path, "", "not valid TOML")
    assert err.key == ""
    assert re.search(r"line \d+", str(err)), str(err)  # says where


def test_duplicate_key_is_invalid_toml(tmp_path):
    path = write(tmp_path, BASE.replace("frames = 2", "frames = 2\nframes = 3"))
    expect_error(path, "", "not valid TOML")


def test_missing_file(tmp_path):
    path = tmp_path / "nowhere" / "missing.toml"
    err = expect_error(path, "", "file not found")
    assert str(err) == f"{path}: file not found"


def test_directory_instead_of_a_file(tmp_path):
    expect_error(tmp_path, "", "cannot read")


def test_non_finite_number(tmp_path):
    path = write(tmp_path, replace_line(BASE, "bond_break_strain = 0.01", "bond_break_strain = nan"))
    expect_error(path, "material.bond_break_strain", "finite")


@pytest.mark.parametrize("value", ["inf", "nan"])
def test_non_finite_whole_number(tmp_path, value):
    path = write(tmp_path, replace_line(BASE, "elements = 64", f"elements = {value}"))
    expect_error(path, "wall.elements", "expected a whole number")


def test_bool_inside_a_vector(tmp_path):
    path = write(tmp_path, replace_line(BASE, "size_m = [0.2, 0.2, 0.08]", "size_m = [0.2, true, 0.08]"))
    expect_error(path, "wall.size_m")


# --- --set overrides -----------------------------------------------------------------------------

def test_override_a_number():
    base = load_scene(DEFAULT).material.bond_break_strain
    assert base != 0.02
    scene = load_scene(DEFAULT, ["material.bond_break_strain=0.02"])
    assert scene.material.bond_break_strain == 0.02
    assert load_scene(DEFAULT).material.bond_break_strain == base  # the file's value: nothing left behind


def test_override_a_whole_number_and_a_bool():
    scene = load_scene(DEFAULT, ["wall.elements=64", "floor.enabled=false", "sim.frames=2"])
    assert scene.wall.elements == 64 and isinstance(scene.wall.elements, int)
    assert scene.floor.enabled is False
    assert scene.sim.frames == 2


def test_override_a_vector():
    scene = load_scene(DEFAULT, ["wall.size_m=[0.2, 0.2, 0.08]", "shots[0].velocity_m_s=[0,0,-20]"])
    assert scene.wall.size_m == (0.2, 0.2, 0.08)
    assert scene.shots[0].velocity_m_s == (0.0, 0.0, -20.0)
    assert scene.shots[1].velocity_m_s == (0.0, 0.0, -15.0)


def test_override_a_string_bare_word():
    scene = load_scene(DEFAULT, ["sim.arch=vulkan", 'sim.integrator="euler"', "name=my run"])
    assert scene.sim.arch == "vulkan"
    assert scene.sim.integrator == "euler"
    assert scene.name == "my run"


def test_override_a_shot():
    scene = load_scene(DEFAULT, ["shots[1].time_s=0.3"])
    assert [s.time_s for s in scene.shots] == [0.05, 0.3, 0.85]


def test_override_a_section_the_file_lacks(tmp_path):
    scene = load_scene(write(tmp_path, TWO_ELEMENTS), ["material.density_kg_m3=1000", "bonds.pairs=[[0, 1]]"])
    assert scene.material.density_kg_m3 == 1000.0
    assert scene.bonds.pairs == ((0.0, 1.0),)


def test_later_override_wins():
    scene = load_scene(DEFAULT, ["sim.frames=5", "sim.frames=7"])
    assert scene.sim.frames == 7


def test_parse_override():
    assert parse_override("material.bond_break_strain=0.02") == (["material", "bond_break_strain"], 0.02)
    assert parse_override("shots[0].velocity_m_s = [0, 0, -20]") == (["shots[0]", "velocity_m_s"], [0, 0, -20])
    assert parse_override("sim.arch=vulkan") == (["sim", "arch"], "vulkan")
    assert parse_override("sim.frames=3") == (["sim", "frames"], 3)
    assert parse_override("floor.enabled=true") == (["floor", "enabled"], True)


def test_override_of_an_unknown_key_is_rejected():
    err = expect_error(DEFAULT, "sim.bogus", "unknown key", overrides=["sim.bogus=1"])
    assert "dt_s" in str(err)


def test_override_of_an_unknown_section_is_rejected():
    expect_error(DEFAULT, "simm", "unknown section", overrides=["simm.frames=1"])


def test_override_of_an_unknown_shot_key_is_rejected():
    expect_error(DEFAULT, "shots[2].speed", "unknown key", overrides=["shots[2].speed=1"])


def test_override_gets_the_same_validation():
    expect_error(DEFAULT, "sim.dt_s", "must be >= 0.0 s", overrides=["sim.dt_s=-1"])
    expect_error(DEFAULT, "sim.arch", "'tpu'", overrides=["sim.arch=tpu"])
    expect_error(DEFAULT, "shots[0].velocity_m_s", "expected 3 numbers", overrides=["shots[0].velocity_m_s=[1,2]"])
    expect_error(DEFAULT, "elements", "either [wall] or [elements]", overrides=["elements.positions_m=[[0,0,0]]"])


@pytest.mark.parametrize("index", [3, 10, -1])
def test_override_of_a_shot_out_of_range_is_rejected(index):
    with pytest.raises(SceneError) as info:
        load_scene(DEFAULT, [f"shots[{index}].time_s=0.3"])
    err = info.value
    assert err.key == f"shots[{index}].time_s"
    assert f"there is no shot {index}" in str(err)
    assert "the scene has 3" in str(err)


def test_override_of_a_shot_in_a_scene_without_shots_is_rejected(tmp_path):
    with pytest.raises(SceneError, match=r"there is no shot 0 \(the scene has 0\)"):
        load_scene(write(tmp_path, TWO_ELEMENTS), ["shots[0].time_s=0.3"])


def test_override_without_equals_is_rejected():
    with pytest.raises(SceneError, match=r"^--set: override 'sim\.frames' must look like section\.key=value"):
        load_scene(DEFAULT, ["sim.frames"])


def test_override_below_a_value_is_rejected():
    with pytest.raises(SceneError, match="is not a section") as info:
        load_scene(DEFAULT, ["name.first=x"])
    assert info.value.key == "name"


def test_override_with_a_non_numeric_shot_index_is_rejected():
    with pytest.raises(SceneError):
        load_scene(DEFAULT, ["shots[x].time_s=0.3"])


# --- Python API ----------------------------------------------------------------------------------

def test_api_exports():
    assert sim.Scene is Scene and sim.SceneError is SceneError and sim.validate_scene is validate_scene
    assert issubclass(SceneError, ValueError)


def test_api_valid_scene_is_normalised():
    scene = validate_scene(sim.Scene(wall=WallSpec(size_m=[0.2, 0.2, 0.08], elements=64.0),
                                     shots=[Shot(position_m=[0, 0.1, 0.2], time_s=0)]))
    assert scene.wall.size_m == (0.2, 0.2, 0.08)
    assert scene.wall.elements == 64 and isinstance(scene.wall.elements, int)
    assert scene.shots[0].position_m == (0.0, 0.1, 0.2)
    assert isinstance(scene.shots[0].time_s, float)


def test_api_bad_value_names_the_key():
    with pytest.raises(SceneError) as info:
        validate_scene(sim.Scene(material=MaterialSpec(bond_break_strain=-0.01)))
    err = info.value
    assert err.key == "material.bond_break_strain"
    assert err.source == "<scene>"
    assert str(err).startswith("<scene>: material.bond_break_strain: ")
    assert "out of range: must be > 0.0" in str(err)


def test_api_error_names_the_given_source():
    with pytest.raises(SceneError, match=r"^my_script\.py: wall\.element_radius_m: .*must be > 0\.0 m"):
        validate_scene(sim.Scene(wall=WallSpec(element_radius_m=-0.017)), "my_script.py")


def test_api_bad_choice_and_type():
    with pytest.raises(SceneError, match=r"sim\.arch: 'tpu' is not one of"):
        validate_scene(sim.Scene(sim=SimSpec(arch="tpu")))
    with pytest.raises(SceneError, match=r"sim\.dt_s: expected a number"):
        validate_scene(sim.Scene(sim=SimSpec(dt_s="fast")))
    with pytest.raises(SceneError, match=r"sim\.frames: expected a whole number"):
        validate_scene(sim.Scene(sim=SimSpec(frames=1.5)))


def test_api_bad_shot():
    with pytest.raises(SceneError, match=r"shots\[1\]\.radius_m: 0\.0 is out of range: must be > 0\.0 m"):
        validate_scene(sim.Scene(shots=[Shot(), Shot(radius_m=0.0)]))
    with pytest.raises(SceneError, match=r"shots\[0\]\.velocity_m_s: expected 3 numbers"):
        validate_scene(sim.Scene(shots=[Shot(velocity_m_s=(0.0, -15.0))]))


def test_api_both_wall_and_elements():
    with pytest.raises(SceneError, match=r"elements: give either \[wall\] or \[elements\]"):
        validate_scene(sim.Scene(wall=WallSpec(), elements=ElementsSpec(positions_m=((0, 0, 0),))))


def test_api_cross_field_checks():
    elems = ElementsSpec(positions_m=((0, 0, 0), (0.04, 0, 0)), velocities_m_s=((0, 0, 0),))
    with pytest.raises(SceneError, match=r"elements\.velocities_m_s: has 1 entries but there are 2 elements"):
        validate_scene(sim.Scene(elements=elems))
    with pytest.raises(SceneError, match=r"bonds\.pairs: every pair must name two different elements in 0\.\.1"):
        validate_scene(sim.Scene(elements=ElementsSpec(positions_m=((0, 0, 0), (0.04, 0, 0))),
                                 bonds=sim.BondSpec(pairs=((0, 2),))))
