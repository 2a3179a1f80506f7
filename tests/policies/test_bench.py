"""``cuas bench train --quick``: every figure it documents, finite and positive, from real runs."""

import math

import pytest

from gcs.link.launch import make_link
from policies import bench


@pytest.fixture(scope="module")
def out() -> dict:
    return bench.run(quick=True, make_link=make_link)  # the MAVLink figures need the station's link


def test_quick_train_bench_reports_every_figure(out):
    names = [
        "update_ms",
        "update_ms_torch",
        "train_ticks_per_s_inproc",
        "train_ticks_per_cpu_s_inproc",
        "train_ticks_per_s_inproc_truth",
        "train_ticks_per_s_inproc_16x512",
        "train_ticks_per_s_inproc_no_updates",
        "train_ticks_per_s_mavlink",
        "mavlink_over_inproc",
    ]
    for name in names:
        assert math.isfinite(out[name]) and out[name] > 0, (name, out.get(name), out.get("mavlink_note"))
    assert out["train_ticks_per_s_inproc_min"] <= out["train_ticks_per_s_inproc"] <= out["train_ticks_per_s_inproc_max"]


@pytest.mark.timing
def test_the_in_process_training_uses_one_core(out):
    # as much CPU time as wall time, not two cores' worth (on a quiet machine: a loaded one stretches the wall time)
    assert out["train_ticks_per_cpu_s_inproc"] > 0.6 * out["train_ticks_per_s_inproc"]
