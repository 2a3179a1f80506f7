"""Quality figures of issue 4 on the ``overloaded`` scenario (50 allies vs 100 enemies).

The default run scores one seed over 80 ticks; ``-m slow`` runs the full 5 seeds x 300 ticks
(a trial ends earlier when an enemy reaches the area). The RMSE criterion is checked like for
like: confirmed tracks in the ticks where their enemy was detected, against the raw detections
of those enemies in those ticks (``rmse_ratio_detected``); the RMSE including coasting ticks is
reported too (``rmse_ratio``).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from estimator.config import TrackerConfig
from estimator.metrics import run_figures
from estimator.scenario_run import record
from estimator.tracker import Tracker
from sim_vehicles.params import WorldParams


def _check(f: dict) -> None:
    assert f["rmse_ratio_detected"] <= 0.5, f
    assert f["confirmed_within_3"] >= 0.95, f
    assert f["false_track_rate"] <= 0.01, f
    assert f["ally_track_ticks"] == 0, f


def test_quality_one_seed_short():
    f = run_figures(record("overloaded", seed=0, ticks=80), Tracker(TrackerConfig(), WorldParams()))
    _check(f)
    assert f["gcs_accuracy"] >= 0.9
    assert f["missed_target_rate"] <= 0.05


@pytest.mark.slow
def test_quality_five_seeds_300_ticks(capsys):
    figs = []
    for seed in range(5):
        f = run_figures(record("overloaded", seed=seed, ticks=300), Tracker(TrackerConfig(), WorldParams()))
        figs.append(f)
    total = {k: float(np.mean([f[k] for f in figs])) for k in figs[0]}
    with capsys.disabled():
        print("\noverloaded, 5 seeds x 300 ticks:", json.dumps({k: round(v, 4) for k, v in total.items()}))
    for f in figs:
        assert f["ally_track_ticks"] == 0, f
    _check(total)


@pytest.mark.slow
def test_quality_with_pursuit_and_neutralizations(capsys):
    """Half the allies chase the nearest enemy and spoof it in range: tracks of neutralized
    drones must go. The false-track bound is looser here (a drone neutralized where only the
    ground radar saw it leaves a ghost until the beam comes back); see docs/estimator.md."""
    figs = []
    for seed in range(5):
        data = record("overloaded", seed=seed, ticks=300, chase_fraction=0.5, fire=True)
        figs.append(run_figures(data, Tracker(TrackerConfig(), WorldParams())))
    total = {k: float(np.mean([f[k] for f in figs])) for k in figs[0]}
    with capsys.disabled():
        print("\noverloaded with pursuit and kills, 5 seeds:", json.dumps({k: round(v, 4) for k, v in total.items()}))
    for f in figs:
        assert f["ally_track_ticks"] == 0, f
    assert total["rmse_ratio_detected"] <= 0.5
    assert total["confirmed_within_3"] >= 0.95
    assert total["false_track_rate"] <= 0.02
