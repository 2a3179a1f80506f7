"""GOSPA and OSPA on hand-worked cases."""

from __future__ import annotations

import math

import numpy as np
import pytest

from estimator.metrics import gospa, match, ospa

C = 50.0


def test_empty_sets():
    assert gospa([], [], C).gospa == 0.0
    assert ospa([], [], C) == 0.0
    assert ospa([[0, 0]], [], C) == C


def test_one_pair_is_its_distance():
    g = gospa([[0.0, 0.0]], [[3.0, 4.0]], C, 2)
    assert g.gospa == pytest.approx(5.0)
    assert (g.missed, g.false) == (0, 0)
    assert ospa([[0.0, 0.0]], [[3.0, 4.0]], C, 2) == pytest.approx(5.0)


def test_missed_targets_cost_c_over_root_two_each():
    g = gospa([[0.0, 0.0], [100.0, 0.0]], [], C, 2)
    assert g.gospa == pytest.approx(math.sqrt(2 * C**2 / 2))  # = c
    assert g.missed == 2


def test_mixed_case_by_hand():
    # truth at (0,0) and (100,0); one estimate at (0,1): d = 1 for the pair, one missed
    g = gospa([[0.0, 0.0], [100.0, 0.0]], [[0.0, 1.0]], C, 2)
    assert g.gospa == pytest.approx(math.sqrt(1.0 + C**2 / 2))
    assert (g.missed, g.false, g.localisation) == (1, 0, pytest.approx(1.0))
    # OSPA: n=1 estimate, m=2 truths: ((1 + c^2 * 1) / 2)^(1/2)
    assert ospa([[0.0, 0.0], [100.0, 0.0]], [[0.0, 1.0]], C, 2) == pytest.approx(math.sqrt((1.0 + C**2) / 2))


def test_beyond_cutoff_is_a_miss_and_a_false_track():
    g = gospa([[0.0, 0.0]], [[60.0, 0.0]], C, 2)
    assert (g.missed, g.false) == (1, 1)
    assert g.gospa == pytest.approx(C)  # sqrt(c^2/2 + c^2/2)
    assert ospa([[0.0, 0.0]], [[60.0, 0.0]], C, 2) == pytest.approx(C)


def test_assignment_is_optimal_not_greedy():
    # greedy would pair (0,0)-(1,0) and leave (2,0)-(-10,0) at distance 12: total 1 + 144
    x = np.array([[0.0, 0.0], [2.0, 0.0]])
    y = np.array([[1.0, 0.0], [-10.0, 0.0]])
    i, j, d = match(x, y, C)
    assert sorted(zip(i.tolist(), j.tolist())) == [(0, 1), (1, 0)]  # 100 + 1 < 1 + 144
    assert gospa(x, y, C, 2).gospa == pytest.approx(math.sqrt(101.0))


def test_order_p_one():
    g = gospa([[0.0, 0.0], [10.0, 0.0]], [[0.0, 2.0]], C, 1)
    assert g.gospa == pytest.approx(2.0 + C / 2)
