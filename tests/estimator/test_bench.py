"""``cuas bench track`` figures exist and are sane (a quick run)."""

from __future__ import annotations

from estimator import bench


def test_quick_bench_gives_flat_figures():
    f = bench.run(quick=True)
    for key in ("track_ms_per_tick_100", "track_ms_per_tick_10", "filterpy_ratio", "filter_only_ratio"):
        assert isinstance(f[key], float) and f[key] > 0
    assert f["filter_only_ratio"] > 2.0  # the batched filter beats a loop of filterpy objects
    assert all(isinstance(v, (int, float, str)) for v in f.values())
