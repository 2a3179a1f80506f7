"""The statistics of a sweep's verdicts: intervals, not point comparisons.

- ``mean_ci``: a mean across runs with a bootstrap percentile interval (resampling the runs);
- ``paired_diff``: the mean difference of two arms run by run (the same seeds in both) with a
  paired bootstrap interval and a paired t-test;
- ``variance_test``: Brown-Forsythe's test (Levene's test on the medians) that two arms' results
  vary differently across runs;
- ``binomial_ci``: a success rate with its exact (Clopper-Pearson) interval;
- ``verdict``: "holds" when an interval lies wholly on the claim's side of a threshold, "does
  not hold" when it lies wholly on the other side, else "inconclusive".

The bootstrap draws from a fixed seed, so the same results give the same intervals.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import stats

LEVEL = 0.95
RESAMPLES = 10_000


def _finite(x) -> np.ndarray:
    x = np.asarray(x, dtype=float).reshape(-1)
    return x[np.isfinite(x)]


def _bootstrap_means(x: np.ndarray, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, x.size, size=(RESAMPLES, x.size))
    return x[idx].mean(axis=1)


def _round(v: float | None, nd: int = 4) -> float | None:
    return None if v is None or not math.isfinite(v) else round(float(v), nd)


def mean_ci(x, seed: int = 0) -> dict:
    """Mean across runs, sample std (ddof 1) and the bootstrap percentile interval of the mean."""
    v = _finite(x)
    if v.size == 0:
        return {"mean": None, "std": None, "lo": None, "hi": None, "n": 0}
    if v.size == 1:
        return {"mean": _round(v[0]), "std": 0.0, "lo": None, "hi": None, "n": 1}
    b = _bootstrap_means(v, seed)
    a = (1.0 - LEVEL) / 2.0
    return {
        "mean": _round(v.mean()),
        "std": _round(v.std(ddof=1)),
        "lo": _round(np.quantile(b, a)),
        "hi": _round(np.quantile(b, 1.0 - a)),
        "n": int(v.size),
    }


def paired_diff(x, y, seed: int = 0) -> dict:
    """``x - y`` run by run (pairs where both are finite): mean, bootstrap interval, paired t-test."""
    x, y = np.asarray(x, dtype=float).reshape(-1), np.asarray(y, dtype=float).reshape(-1)
    ok = np.isfinite(x) & np.isfinite(y)
    d = x[ok] - y[ok]
    out = mean_ci(d, seed)
    out["p_t"] = None
    if d.size >= 2 and np.std(d) > 0:
        out["p_t"] = _round(float(stats.ttest_rel(x[ok], y[ok]).pvalue))
    elif d.size >= 2:  # every pair differs by the same amount: the interval is a point
        out["lo"] = out["hi"] = out["mean"]
    return out


def variance_test(x, y) -> dict:
    """Brown-Forsythe test of equal spread; ``ratio`` = std(x) / std(y)."""
    x, y = _finite(x), _finite(y)
    if x.size < 2 or y.size < 2:
        return {"p": None, "std_x": None, "std_y": None, "ratio": None}
    sx, sy = float(x.std(ddof=1)), float(y.std(ddof=1))
    p = None
    if sx > 0 or sy > 0:
        p = float(stats.levene(x, y, center="median").pvalue)
    return {"p": _round(p), "std_x": _round(sx), "std_y": _round(sy), "ratio": _round(sx / sy) if sy > 0 else None}


def binomial_ci(successes: int, n: int) -> dict:
    """A success rate with its exact 95 % (Clopper-Pearson) interval."""
    if n <= 0:
        return {"rate": None, "lo": None, "hi": None, "k": 0, "n": 0}
    ci = stats.binomtest(int(successes), int(n)).proportion_ci(confidence_level=LEVEL, method="exact")
    return {
        "rate": _round(successes / n),
        "lo": _round(ci.low),
        "hi": _round(ci.high),
        "k": int(successes),
        "n": int(n),
    }


def verdict(lo: float | None, hi: float | None, threshold: float = 0.0, above: bool = True) -> str:
    """Does the interval [lo, hi] lie above (``above``) or below ``threshold``?"""
    if lo is None or hi is None:
        return "not measured"
    if above:
        return "holds" if lo > threshold else "does not hold" if hi < threshold else "inconclusive"
    return "holds" if hi < threshold else "does not hold" if lo > threshold else "inconclusive"


def both(*verdicts: str) -> str:
    """Every part holds: holds; any part contradicted: does not hold; else inconclusive."""
    if any(v == "not measured" for v in verdicts):
        return "not measured"
    if all(v == "holds" for v in verdicts):
        return "holds"
    if any(v == "does not hold" for v in verdicts):
        return "does not hold"
    return "inconclusive"
