"""bench/work_precision.py's numpy helpers against hand-computed answers (no simulation runs)."""
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # bench/ is imported from the repository root, as the scripts do
    sys.path.insert(0, str(ROOT))

from bench import work_precision as wp  # noqa: E402


def test_pareto_front_keeps_exactly_the_undominated_points():
    times = [1.0, 2.0, 3.0, 4.0, 5.0, 2.5]
    errors = [5.0, 3.0, 4.0, 1.0, 1.0, np.nan]  # (3, 4) is beaten by (2, 3); (5, 1) by (4, 1); nan: diverged
    assert wp.pareto_front(times, errors).tolist() == [True, True, False, True, False, False]


def test_pareto_front_ties_and_zero_errors():
    # two identical points dominate neither each other; an error of 0 beats every slower point
    assert wp.pareto_front([1.0, 1.0, 2.0], [0.5, 0.5, 0.1]).tolist() == [True, True, True]
    assert wp.pareto_front([1.0, 2.0, 3.0], [0.0, 0.0, 0.0]).tolist() == [True, False, False]


def test_rms_position_error_in_radii():
    ref = np.zeros((2, 2, 3))
    pos = ref.copy()
    pos[0, 0] = [3.0, 4.0, 0.0]  # |d|^2 = 25
    pos[1, 1] = [0.0, 0.0, 1.0]  # |d|^2 = 1
    # sqrt((25 + 0 + 0 + 1) / 4) / 0.5
    assert wp.rms_position_error(pos, ref, 0.5) == pytest.approx(np.sqrt(6.5) / 0.5, rel=1e-12)
    assert wp.rms_position_error(ref, ref, 0.017) == 0.0
    with pytest.raises(ValueError):
        wp.rms_position_error(pos[:1], ref, 1.0)


def test_energy_drift_is_the_worst_deviation_over_the_scale():
    assert wp.energy_drift([10.0, 10.5, 9.0, 10.2], 10.0, 4.0) == pytest.approx(0.25)


def test_mass_weighted_cdf():
    assert wp.mass_weighted_cdf([2.0, 1.0, 1.0], [0.5, 1.0, 1.5, 2.0]).tolist() == [0.0, 0.5, 0.5, 1.0]


def test_fragment_size_ks_leaves_the_largest_fragment_out():
    a, b = [10.0, 1.0, 1.0, 2.0], [8.0, 2.0, 2.0]
    # debris [1, 1, 2] against [2, 2]: mass CDFs 0.5 / 1 and 0 / 1 at masses 1 / 2
    assert wp.fragment_size_ks(a, b) == pytest.approx(0.5)
    # with the largest fragments the CDFs are 2/14, 4/14, 4/14, 1 and 0, 4/12, 1, 1 at 1, 2, 8, 10:
    # the distance is the jump at the larger wall piece, 1 - 4/14
    assert wp.fragment_size_ks(a, b, exclude_largest=False) == pytest.approx(5.0 / 7.0)
    assert wp.fragment_size_ks(a, list(reversed(a))) == 0.0
    assert wp.fragment_size_ks([5.0], [5.0]) == 0.0   # nothing broke in either
    assert wp.fragment_size_ks([5.0], [4.0, 1.0]) == 1.0  # debris on one side only


def test_seed_spread_and_within_noise():
    assert wp.seed_spread(0.40, [0.43, 0.38]) == pytest.approx(0.03)
    assert wp.seed_spread("a", ["bb", "dddd"], lambda x, y: abs(len(x) - len(y))) == 3
    assert np.isnan(wp.seed_spread(0.4, []))
    assert wp.within_noise(0.02, 0.03) and wp.within_noise(0.03, 0.03)
    assert not wp.within_noise(0.031, 0.03)
    assert not wp.within_noise(np.nan, 0.03) and not wp.within_noise(0.0, np.nan)


def test_noise_is_the_larger_spread_and_the_perturbed_ball_is_barely_faster():
    assert wp.noise_yardstick(0.0004, 0.0016) == 0.0016 and wp.noise_yardstick(0.003, 0.001) == 0.003
    assert wp.noise_yardstick(np.nan, 0.002) == 0.002 and np.isnan(wp.noise_yardstick(np.nan, np.nan))
    from sim import load_scene
    scene = load_scene(wp.FRACTURE_SCENE, wp.FRACTURE_OVERRIDES)
    faster = load_scene(wp.FRACTURE_SCENE, wp.FRACTURE_OVERRIDES + wp.perturbed_shot(scene))
    v, w = np.array(scene.shots[0].velocity_m_s), np.array(faster.shots[0].velocity_m_s)
    assert np.allclose(w, v * (1 + wp.PERTURBATION), rtol=1e-12, atol=0) and not np.array_equal(v, w)


def test_frame_dt_rounds_as_the_scene_does():
    from sim.scene import Scene, SimSpec
    for dt in (2.5e-5, 3.125e-6, 4.61e-5, 1.0 / 60.0 / 400.0):
        scene = Scene(sim=SimSpec(dt_s=dt, frame_rate_hz=60.0))
        assert wp.frame_dt(dt, 60.0) == (scene.steps_per_frame, scene.dt)
    assert wp.frame_dt(2.5e-5, 60.0)[0] == 667
    assert wp.frame_dt(1.0 / 60.0 / 400.0, 60.0)[0] == 400


def test_stepping_time_replaces_a_compiling_first_frame_by_the_median():
    assert wp.stepping_time([2.0, 0.1, 0.3, 0.2], True) == pytest.approx(0.6 + 0.2)
    assert wp.stepping_time([2.0, 0.1, 0.3, 0.2], False) == pytest.approx(2.6)


def test_the_sweep_holds_the_default_once_and_every_combination():
    bound = 3.43e-5
    full = wp.make_settings(bound, 60.0, quick=False)
    assert len(full) == 3 * 2 * 2
    assert sum(wp.is_default(s, 60.0, bound) for s in full) == 1
    assert sorted({s.steps_per_frame for s in full}, reverse=True) == [972, 486, 389]
    assert {(s.integrator, s.precision) for s in full} == {(i, p) for i in ("verlet", "euler") for p in ("f32", "f64")}
    quick = wp.make_settings(bound, 60.0, quick=True)
    assert len(quick) == 2 and wp.is_default(quick[0], 60.0, bound) and quick[1].integrator == "euler"


def test_markdown_table_has_one_cell_per_column():
    errors = dict.fromkeys({**wp.ELASTIC_MEASURES, **wp.FRACTURE_MEASURES}, 0.001)
    row = {"setting": "verlet f32 dt 25 us", "default": True, "steps_per_frame": 667,
           "elastic": {"wall_s": 1.0}, "fracture": {"wall_s": 2.0}, "errors": {**errors, "shape_iou": None},
           "pareto": dict.fromkeys(errors, True), "within_noise": dict.fromkeys(wp.FRACTURE_MEASURES, True)}
    lines = wp.markdown_table([row, {**row, "default": False}]).splitlines()
    assert len(lines) == 4
    assert len({line.count("|") for line in lines}) == 1  # no stray | in a header or a cell
    assert "(default)" in lines[2] and "**0.0010**" in lines[2] and "| - |" in lines[2]
