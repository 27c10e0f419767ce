"""Fracture measures: standing fragments, shape IoU, Rosin-Rammler fit on known distributions."""
import math

import numpy as np
import pytest

from sim.measure.metrics import (fragment_statistics, rosin_rammler_fit, shape_iou, shape_statistics, standing_fragment_iou,
                         standing_fragments)


def test_standing_and_iou():
    pos0 = np.zeros((6, 3))
    pos = pos0.copy()
    pos[4:] += [0.0, -0.5, 0.3]  # fragment 2 fell
    frag = np.array([0, 0, 0, 1, 2, 2])
    assert standing_fragments(frag, pos, pos0, 0.034).tolist() == [0, 1]
    hard = np.array([True, True, False, True, False, False])
    # largest standing fragment = {0, 1, 2}; hard = {0, 1, 3}: IoU = 2 / 4
    assert standing_fragment_iou(hard, frag, pos, pos0, 0.034) == pytest.approx(0.5)
    assert standing_fragment_iou(hard, frag, pos + 1.0, pos0, 0.034) == 0.0  # nothing standing
    assert math.isnan(standing_fragment_iou(np.zeros(6, bool), frag, pos, pos0, 0.034))
    # kept = within the tolerance of the start: {0, 1, 2, 3}; hard = {0, 1, 3}: IoU = 3 / 4
    assert shape_iou(hard, pos, pos0, 0.034) == pytest.approx(0.75)
    pos[2] += [0.0, 0.0, 0.0339]   # just inside the tolerance: still kept
    assert shape_iou(hard, pos, pos0, 0.034) == pytest.approx(0.75)
    pos[2] += [0.0, 0.0, 0.0002]   # just outside: gone, and the kept set is the hard set
    assert shape_iou(hard, pos, pos0, 0.034) == pytest.approx(1.0)
    assert shape_iou(hard, pos + 1.0, pos0, 0.034) == 0.0
    assert math.isnan(shape_iou(np.zeros(6, bool), pos, pos0, 0.034))


def test_shape_statistics():
    hard = np.array([True, True, False, False, False, False])
    frag = np.array([0, 1, 2, 3, 3, 4])   # hard split 1 + 1; brittle: single, pair, single
    st = shape_statistics(hard, frag)
    assert st["brittle_single_fraction"] == pytest.approx(0.5)
    assert st["hard_largest_piece_fraction"] == pytest.approx(0.5)
    assert shape_statistics(np.zeros(6, bool), frag)["hard_largest_piece_fraction"] is None


def test_rosin_rammler_recovers_known_parameters():
    """Sizes drawn from a Rosin-Rammler (Weibull in mass) distribution give back d63 and k."""
    rng = np.random.default_rng(0)
    d63, k = 0.05, 1.7
    # mass-weighted Weibull: draw sizes from it and give each fragment equal mass
    sizes = d63 * rng.weibull(k, 20000)
    masses = np.ones_like(sizes)
    fit_d63, fit_k = rosin_rammler_fit(sizes, masses)
    assert fit_d63 == pytest.approx(d63, rel=0.03)
    assert fit_k == pytest.approx(k, rel=0.05)


def test_fragment_statistics_of_a_table():
    counts = np.array([100, 10, 1, 1])
    density = 2400.0
    masses = counts * 0.1
    s = fragment_statistics(counts, masses, density)
    assert s["fragment_count"] == 4 and s["fragments_of_one_element"] == 2
    assert s["largest_fragment_fraction"] == pytest.approx(100 / 112)
    sizes = (6 * masses / density / math.pi) ** (1 / 3)
    assert s["fragment_size_spread"] == pytest.approx(np.log(sizes).std())
    uniform = fragment_statistics(np.ones(50, int), np.full(50, 0.1), density)
    assert uniform["fragment_size_spread"] == pytest.approx(0.0, abs=1e-12) and math.isnan(uniform["rosin_rammler_k"])
