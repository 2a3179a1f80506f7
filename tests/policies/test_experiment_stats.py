"""The intervals and tests behind the sweep's verdicts (``policies.experiment_stats``)."""

from __future__ import annotations

import numpy as np
import pytest

from policies.experiment_stats import binomial_ci, both, mean_ci, paired_diff, variance_test, verdict


def test_binomial_interval_is_clopper_pearson():
    # 2 of 3: the exact interval is about 9-99 %; 0 of 30: [0, 11.6 %]; 27 of 30: [73.5, 97.9 %]
    assert binomial_ci(2, 3)["lo"] == pytest.approx(0.0943, abs=1e-4)
    assert binomial_ci(2, 3)["hi"] == pytest.approx(0.9916, abs=1e-4)
    assert binomial_ci(0, 30)["lo"] == 0.0 and binomial_ci(0, 30)["hi"] == pytest.approx(0.1157, abs=1e-4)
    z = binomial_ci(27, 30)
    assert (z["lo"], z["hi"]) == pytest.approx((0.7347, 0.9789), abs=1e-4) and z["rate"] == 0.9
    assert binomial_ci(0, 0)["rate"] is None


def test_bootstrap_interval_covers_the_mean_and_repeats():
    x = np.array([0.5, 0.6, 0.7, 0.55, 0.65, 0.6, 0.62, 0.58, 0.61, 0.59])
    a, b = mean_ci(x), mean_ci(x)
    assert a == b and a["lo"] < a["mean"] < a["hi"] and a["n"] == 10
    assert a["hi"] - a["lo"] < 0.1 and mean_ci([np.nan, 0.5])["n"] == 1


def test_paired_difference_sees_a_shift_that_unpaired_noise_hides():
    rng = np.random.default_rng(0)
    base = rng.uniform(0.2, 0.8, 10)  # runs differ a lot from each other ...
    better = base + 0.05 + rng.normal(0, 0.01, 10)  # ... the arm is better in every one of them
    d = paired_diff(better, base)
    assert d["lo"] > 0 and d["p_t"] < 0.001 and verdict(d["lo"], d["hi"]) == "holds"
    same = paired_diff(base + rng.normal(0, 0.05, 10), base)
    assert verdict(same["lo"], same["hi"]) == "inconclusive"
    assert verdict(-0.3, -0.1) == "does not hold" and verdict(-0.3, -0.1, above=False) == "holds"


def test_variance_test_separates_spreads():
    rng = np.random.default_rng(1)
    wide, narrow = rng.normal(0.5, 0.2, 10), rng.normal(0.5, 0.02, 10)
    v = variance_test(narrow, wide)
    assert v["p"] < 0.05 and v["ratio"] < 0.5
    assert variance_test(wide, rng.normal(0.5, 0.2, 10))["p"] > 0.05


def test_both_combines_verdicts():
    assert both("holds", "holds") == "holds"
    assert both("holds", "inconclusive") == "inconclusive"
    assert both("inconclusive", "does not hold") == "does not hold"
    assert both("holds", "not measured") == "not measured"
