"""Fracture measures: standing fragments, shape IoU, Rosin-Rammler fit on known distributions."""
import math

import numpy as np
import pytest

from sim.metrics import fragment_statistics, rosin_rammler_fit, shape_iou, standing_fragments


def test_standing_and_iou():
    pos0 = np.zeros((6, 3))
    pos = pos0.copy()
    pos[4:] += [0.0, -0.5, 0.3]  # fragment 2 fell
    frag = np.array([0, 0, 0, 1, 2, 2])
    assert standing_fragments(frag, pos, pos0, 0.034).tolist() == [0, 1]
    hard = np.array([True, True, False, True, False, False])
    # largest standing fragment = {0, 1, 2}; hard = {0, 1, 3}: IoU = 2 / 4
    assert shape_iou(hard, frag, pos, pos0, 0.034) == pytest.approx(0.5)
    assert shape_iou(hard, frag, pos + 1.0, pos0, 0.034) == 0.0  # nothing standing
    assert math.isnan(shape_iou(np.zeros(6, bool), frag, pos, pos0, 0.034))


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
