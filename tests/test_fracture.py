"""Controlled fracture wired into a simulation: strategies, maps from scene files, regroup in place."""
import numpy as np
import pytest
from conftest import ROOT

from sim import SceneError, Simulation, load_scene
from sim.scene.brittleness import load_map
from sim.fracture.grouping import strength_from_levels

SILHOUETTE = ROOT / "scenes" / "silhouette.toml"


@pytest.fixture(scope="module")
def sim():
    scene = load_scene(SILHOUETTE)
    scene.shots = []
    return Simulation.from_scene(scene, arch="cpu")


def test_map_scene_groups_hard_bonds_at_level_zero(sim):
    g = sim.grouping
    assert g.strategy == "hierarchical"
    assert g.hard_bonds.any() and (~g.hard_bonds).any()
    assert np.all(g.levels[g.hard_bonds] == 0) and np.all(g.levels[~g.hard_bonds] >= 1)
    f = sim.fracture_settings
    np.testing.assert_allclose(g.strength, strength_from_levels(g.levels, f.p0, f.pH, f.n))
    fields = sim.arrays()
    np.testing.assert_array_equal(fields["bond_level"], g.levels)
    np.testing.assert_allclose(fields["bond_strength"], g.strength, rtol=1e-6)
    # hard elements are the ones whose centre is on black pixels of the silhouette
    frac = g.hard_elements.mean()
    assert 0.15 < frac < 0.4


def test_regroup_changes_strengths_without_moving_anything(sim):
    sim.step(20)
    before = sim.arrays()
    for n, weak_fraction in ((30.0, (0.0, 0.05)), (0.001, (0.5, 1.0))):
        sim.regroup(n=n, grouping="literal")
        mid = sim.arrays()
        for key in ("elem_pos", "elem_vel", "elem_quat", "elem_omega", "bond_intact"):
            np.testing.assert_array_equal(before[key], mid[key], err_msg=key)
        assert mid["time_s"] == before["time_s"]
        g = sim.grouping
        np.testing.assert_allclose(mid["bond_strength"], strength_from_levels(g.levels, 1.0, 0.001, n), rtol=1e-6)
        # n = 30: only the top levels are weak; n = 0.001: everything above level 0 is
        assert weak_fraction[0] <= (mid["bond_strength"] < 0.01).mean() <= weak_fraction[1]
    sim.regroup(load_map(ROOT / "maps" / "upper_half_brittle.png"), n=30.0)
    after = sim.arrays()
    np.testing.assert_array_equal(before["elem_pos"], after["elem_pos"])
    from sim.fracture.grouping import bond_levels
    md = sim.model
    np.testing.assert_array_equal(sim.grouping.levels, bond_levels(md.bond_pairs, md.bond_rest_length,
                                                                    md.n_elements, sim.grouping.hard_bonds))
    y = sim.model.elem_pos0[:, 1]
    assert sim.grouping.hard_elements[y < 0.49].all() and not sim.grouping.hard_elements[y > 0.51].any()
    sim.step(5)  # still steps after a regroup
    assert sim.time_s > before["time_s"]


def test_shape_grouping_in_a_simulation_and_anchors_that_follow_the_map(sim):
    """The default rule under a map: shape bonds level 0, outline at the top level, brittle anchors
    as weak as that level; the literal rule leaves every anchor at full strength."""
    from sim.fracture.grouping import shape_levels
    md = sim.model
    g = sim.regroup(load_map(ROOT / "maps" / "silhouette.png"), grouping="shape", n=30.0)
    f = sim.fracture_settings
    hard = g.hard_elements
    np.testing.assert_array_equal(g.levels, shape_levels(md.bond_pairs, md.bond_rest_length, md.n_elements, hard,
                                                         f.piece_level, f.ring_level))
    ends = hard[md.bond_pairs]
    np.testing.assert_array_equal(g.hard_bonds, ends.all(axis=1))
    assert g.top_level == f.piece_level + 1
    assert np.all(g.levels[ends[:, 0] != ends[:, 1]] == g.top_level)
    anchors = sim.control.elem_anchor_strength.to_numpy()
    np.testing.assert_allclose(anchors, np.where(hard, f.p0, f.pH), rtol=1e-6)
    sim.regroup(grouping="literal")
    np.testing.assert_array_equal(sim.control.elem_anchor_strength.to_numpy(), 1.0)
    sim.regroup(grouping="shape")
    sim.reset()  # a reset keeps the anchors' strengths with the bonds'
    np.testing.assert_allclose(sim.control.elem_anchor_strength.to_numpy(), np.where(hard, f.p0, f.pH), rtol=1e-6)


def test_baselines_have_the_matched_mean_strength():
    scene = load_scene(SILHOUETTE)
    scene.shots = []
    s = Simulation.from_scene(scene, arch="cpu")
    hier = s.grouping.strength.copy()
    hard = s.grouping.hard_bonds
    uni = s.regroup(strategy="uniform", uniform_strength=0.0)
    assert np.all(uni.strength == uni.strength[0]) and uni.strength[0] == pytest.approx(hier.mean())
    binary = s.regroup(strategy="binary")
    assert np.all(binary.strength[hard] == 1.0)
    assert binary.strength[~hard] == pytest.approx(np.full((~hard).sum(), hier[~hard].mean()))
    fixed = s.regroup(strategy="uniform", uniform_strength=0.3)
    assert np.all(fixed.strength == 0.3)


def test_bad_map_in_a_scene_names_the_key(tmp_path):
    text = SILHOUETTE.read_text().replace("../maps/silhouette.png", "no_such_map.png")
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(SceneError, match=r"fracture\.map.*no_such_map\.png"):
        load_scene(path)
    with pytest.raises(SceneError, match="binary strategy needs a brittleness map"):
        load_scene(ROOT / "scenes" / "default.toml", ["fracture.strategy=binary"])


def test_every_shipped_scene_loads_and_map_scenes_aim_at_brittle_pixels():
    from sim.scene.brittleness import wall_face_uv
    from sim.scene.file import read_toml
    for path in sorted((ROOT / "scenes").glob("*.toml")):
        if "batch" in read_toml(path):  # a batch file (shatterbox batch), not a scene
            continue
        scene = load_scene(path)
        assert scene.shots, path
        if scene.fracture.map:
            bmap = load_map((path.parent / scene.fracture.map).resolve())
            pts = np.array([s.position_m for s in scene.shots])
            u, v = wall_face_uv(pts, (-0.5, 0.0, -0.04), (0.5, 1.0, 0.04))
            assert not bmap.is_hard(u, v).any(), f"{path.name}: a shot is aimed at the hard region"


@pytest.mark.slow
def test_anchors_under_the_brittle_region_let_go_first():
    """The kernel breaks each anchor at its own strength: pushed sideways, a tiny wall under the
    silhouette map (feet hard, the floor between them brittle) loses anchors only under the brittle
    region, and some of those go; the literal rule (every anchor at full strength) loses none."""
    broken = {}
    for grouping in ("shape", "literal"):
        scene = load_scene(ROOT / "tests" / "scenes" / "tiny_wall.toml",
                           [f'fracture.map="{(ROOT / "maps" / "silhouette.png").as_posix()}"',
                            "fracture.strategy=hierarchical", f"fracture.grouping={grouping}"])
        scene.shots = []
        s = Simulation.from_scene(scene, arch="cpu")
        s.set_gravity((3.0, -9.81, 0.0))
        for _ in range(6):
            s.step_frame()
        snap = s.state.to_numpy()
        anchors = s.model.anchor_elem
        broken[grouping] = anchors[~snap["elem_anchored"][anchors]]
        hard = s.grouping.hard_elements
    assert len(broken["shape"]) > 0 and not hard[broken["shape"]].any()
    assert len(broken["literal"]) == 0
    assert hard[s.model.anchor_elem].any() and (~hard[s.model.anchor_elem]).any()


def _rotate(axis_angle, v):
    """Rodrigues: v rotated by the rotation vector axis_angle (numpy, rows)."""
    angle = np.linalg.norm(axis_angle, axis=1, keepdims=True)
    k = axis_angle / np.maximum(angle, 1e-300)
    return (v * np.cos(angle) + np.cross(k, v) * np.sin(angle)
            + k * np.sum(k * v, axis=1, keepdims=True) * (1.0 - np.cos(angle)))


def test_bend_bound_clears_only_bends_below_the_limit():
    """The bond loop's cheap bend test (bend_clear, no rotation into the body frame) may say
    "clear" only where the exact test (bend_exceeds) finds no break: 20000 random bond ends with
    their reference tilted up to 0.02 rad from the attachment point, bent from 0 to 0.3 rad, at
    limits from 0.001 to 0.3 rad; and it must clear most of the ends well inside the limit."""
    import taichi as ti
    from sim.runtime import init_taichi
    from sim.step.forces import bend_clear, bend_clear_bound, bend_exceeds
    from sim.step.quat import angle_between, quat_rotate, quat_rotate_inv
    init_taichi("cpu", "f32")  # the default precision, where rounding is coarsest (as this file's runs)
    rng = np.random.default_rng(7)
    n = 20_000

    def random_dirs(count):
        v = rng.standard_normal((count, 3))
        return v / np.linalg.norm(v, axis=1, keepdims=True)

    quat = rng.standard_normal((n, 4))
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    attach = 0.017 * random_dirs(n)                                   # body frame, half a bond
    tilt = rng.uniform(0.0, 0.02, n)
    side = np.cross(attach, random_dirs(n))
    side /= np.linalg.norm(side, axis=1, keepdims=True)
    ref = _rotate(side * tilt[:, None], attach) * 2.0                # the reference direction, body frame
    bend = rng.uniform(0.0, 0.3, n)
    side2 = np.cross(ref, random_dirs(n))
    side2 /= np.linalg.norm(side2, axis=1, keepdims=True)
    d_body = _rotate(side2 * bend[:, None], ref) * rng.uniform(0.9, 1.1, n)[:, None]
    limit = rng.uniform(0.001, 0.3, n)
    out = np.zeros((n, 3), np.int32)

    @ti.kernel
    def evaluate(q: ti.types.ndarray(), att: ti.types.ndarray(), rf: ti.types.ndarray(), db: ti.types.ndarray(),
                 lim: ti.types.ndarray(), res: ti.types.ndarray()):
        for i in range(n):
            qi = ti.Vector([q[i, 0], q[i, 1], q[i, 2], q[i, 3]])
            a = ti.Vector([att[i, 0], att[i, 1], att[i, 2]])
            r = ti.Vector([rf[i, 0], rf[i, 1], rf[i, 2]])
            d = quat_rotate(qi, ti.Vector([db[i, 0], db[i, 1], db[i, 2]]))  # the centre line, world frame
            tilt_i = angle_between(a, r)  # as capture_reference measures it
            bound = bend_clear_bound(lim[i], tilt_i, a.norm_sqr())
            res[i, 0] = ti.cast(bend_clear(d, d.dot(d), quat_rotate(qi, a), bound), ti.i32)
            dir_body = quat_rotate_inv(qi, d)
            res[i, 1] = ti.cast(bend_exceeds(dir_body, r, dir_body, r, lim[i]), ti.i32)

    evaluate(quat, attach, ref, d_body, limit, out)
    clear, exceeds = out[:, 0].astype(bool), out[:, 1].astype(bool)
    assert exceeds.sum() > 0.3 * n and (~exceeds).sum() > 0.3 * n  # both sides of the limit are tried
    assert not np.any(clear & exceeds)
    well_inside = bend + tilt < 0.9 * limit
    assert well_inside.sum() > 0.1 * n
    assert clear[well_inside].mean() > 0.99


def test_twist_arctangent_is_accurate_to_f32_rounding():
    """The bond loop's arctangent (no libm call) against numpy's in f64, over every branch: the short
    series below 0.0625 (where a bond's half twist nearly always is), the polynomial and its two
    range reductions, and both signs: the series within 0.64 f32 ulp of the true value (measured),
    the polynomial within 2.1 (its (t - 1) / (t + 1) reduction rounds)."""
    import taichi as ti
    from sim.runtime import init_taichi
    from sim.step.quat import atan_f32
    init_taichi("cpu", "f32")
    x = np.concatenate([np.geomspace(1e-8, 1e4, 20_000), np.linspace(0.06, 0.065, 2001), [0.0625]]).astype(np.float32)
    x = np.concatenate([x, -x])
    out = np.zeros(len(x), np.float32)

    @ti.kernel
    def evaluate(v: ti.types.ndarray(), res: ti.types.ndarray()):
        for i in range(v.shape[0]):
            res[i] = atan_f32(v[i])

    evaluate(x, out)
    exact = np.arctan(x.astype(np.float64))
    ulp = np.spacing(np.abs(exact).astype(np.float32)).astype(np.float64)
    error = np.abs(out - exact) / ulp
    short = np.abs(x) < 0.0625
    assert error[short].max() <= 1.0
    assert error.max() <= 2.5
