"""Same seed, same first 100 updates over the MAVLink link and in-process (losses to 1e-6)."""

import shutil
import tempfile
from pathlib import Path

import pytest

from policies.train_config import TrainConfig
from policies.training import train

SMALL_YAML = """
description: a quick trial for tests
allies: {count: [2, 3], spawn_radius_m: [0.0, 50.0]}
enemies: {count: [1, 2], spawn_distance_m: [300.0, 400.0], speed_m_s: [3.0, 3.0]}
"""


def test_same_first_100_updates_over_mavlink_and_inproc():
    launch = pytest.importorskip("gcs.link.launch")  # the ground station's links (policies has the in-process one only)
    short = Path(tempfile.mkdtemp(prefix="cuas", dir="/tmp"))  # the clock message carries 64 bytes of path
    path = short / "small.yaml"
    path.write_text(SMALL_YAML)
    logs = {}
    for link in ("inproc", "mavlink"):
        cfg = TrainConfig(
            scenario=str(path),
            link=link,
            trials=6,
            seed=7,
            learning_starts=50,
            train_every=1,
            log_updates=100,
            advice=0.3,
        )
        try:
            logs[link] = train(cfg, None, make_link=launch.make_link)["update_log"]
        finally:
            if link == "mavlink":
                shutil.rmtree(short, ignore_errors=True)
    a, b = logs["inproc"], logs["mavlink"]
    assert len(a) == len(b) == 100
    for x, y in zip(a, b):
        for k in x:
            assert x[k] == pytest.approx(y[k], abs=1e-6, nan_ok=True), (x["update"], k)
