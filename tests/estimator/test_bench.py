"""``cuas bench track`` figures exist and are sane (a quick run); the speed-up it claims only in the timing tier."""

from __future__ import annotations

import pytest

from estimator import bench


@pytest.fixture(scope="module")
def figures() -> dict:
    return bench.run(quick=True)


def test_quick_bench_gives_flat_figures(figures):
    f = figures
    for key in ("track_ms_per_tick_100", "track_ms_per_tick_10", "filterpy_ratio", "filter_only_ratio"):
        assert isinstance(f[key], float) and f[key] > 0
    assert all(isinstance(v, (int, float, str)) for v in f.values())


@pytest.mark.timing
def test_the_batched_filter_beats_a_loop_of_filterpy_objects(figures):
    assert figures["filter_only_ratio"] > 2.0
