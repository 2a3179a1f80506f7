"""``cuas bench train --quick``: every figure it documents, finite and positive, from real runs."""

import math

from gcs.link.launch import make_link
from policies import bench


def test_quick_train_bench_reports_every_figure():
    out = bench.run(quick=True, make_link=make_link)  # the MAVLink figures need the station's link
    names = ["update_ms", "update_ms_torch", "train_ticks_per_s_inproc", "train_ticks_per_cpu_s_inproc",
             "train_ticks_per_s_inproc_truth", "train_ticks_per_s_inproc_16x512",
             "train_ticks_per_s_inproc_no_updates", "train_ticks_per_s_mavlink", "mavlink_over_inproc"]
    for name in names:
        assert math.isfinite(out[name]) and out[name] > 0, (name, out.get(name), out.get("mavlink_note"))
    # one core: the in-process training used about as much CPU time as wall time, not two cores' worth
    assert out["train_ticks_per_cpu_s_inproc"] > 0.6 * out["train_ticks_per_s_inproc"]
    assert out["train_ticks_per_s_inproc_min"] <= out["train_ticks_per_s_inproc"] <= out["train_ticks_per_s_inproc_max"]
