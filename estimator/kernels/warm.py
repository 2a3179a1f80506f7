"""``compile_all``: every kernel compiled (or loaded from the cache) for the argument types the
tracker gives it, so that no process pays the compilation (``make kernels`` runs it)."""

from __future__ import annotations

import numpy as np

from estimator.association import LIMITS, Candidates
from estimator.classify import Likelihoods, prior
from estimator.detections import ScanArrays
from estimator.kernels import (
    association,
    classify,
    detections,
    gating,
    initiator,
    kalman,
    lifecycle,
    measurement,
    passes,
)
from estimator.lifecycle import LifeRules, ReportRules
from estimator.measurement import NoiseVariances
from estimator.passes import PassRules
from estimator.types import SENSOR_CODES, Detections, Gaussians, TrackStates, Updates, new_tracks


def compile_all() -> None:
    """Call each kernel once on small arrays of the tracker's types."""
    i, f2, f3 = np.zeros(3, dtype=np.int64), np.zeros((3, 2)), np.ones((3, 3))
    x, p = np.zeros((3, 4)), np.tile(np.eye(4), (3, 1, 1))
    states, meas, given = TrackStates(x, p), Gaussians(f2, f3), Updates(i, i.copy())
    dets = Detections(f2, f2.copy(), i, i.copy(), i.copy(), i.copy())
    cols = new_tracks(np.arange(3), 0.0, prior(3))
    kalman.predict(x, p, np.eye(4), np.eye(4))
    kalman.update(x, p, f2, f3)
    kalman.update_rows(x.copy(), p.copy(), i, f2, f3)
    kalman.fuse_measurements(i, f2, f3, 3)
    gating.strip_pairs(f2, f2, np.ones(3))
    gating.gate(meas, meas, 9.0)
    association.min_cost_assignment(np.ones((2, 3)))
    association.assign(Candidates(i, i.copy(), np.zeros(3)), 3, LIMITS)
    association.assign_rounds(np.ones((3, 2)), np.arange(3))
    passes.first_pass(states, f2, dets, f3, i.copy(), PassRules(400.0, 16.0, 9.0, -2, LIMITS))
    passes.rescue_pairs(states, i, 1.0, meas, i, i.copy(), 16.0)
    passes.weak_split(given, meas, cols, np.zeros(3), 3.0)
    passes.fused_updates(given, meas, 3)
    passes.mark_updated(i, given, cols, 1.0, i.copy(), i)
    initiator.births(meas, i, 16.0)
    classify.update(given, dets, cols, SENSOR_CODES, Likelihoods(-0.1, -1.0, -13.0))
    classify.payload_of(np.ones((3, 4)), 0.5)
    measurement.detection_cov(f2, f2, NoiseVariances(1.0, 1.0, 0.01))
    detections.flatten(ScanArrays(i, f2, np.array([3, 0, 0]), f2, i.copy()), SENSOR_CODES, 1e7)
    lifecycle.ground_radar_beams(dets, SENSOR_CODES)
    lifecycle.life_cycle(
        cols,
        states,
        f2,
        np.zeros((0, 5)),
        1.0,
        LifeRules(3, 2, 1e4, 5.0, 3, 1000.0, 3, 1000.0, 0.02, 4.0, 9.0, 1.0, 400.0),
    )
    lifecycle.snapshot(cols, states, np.ones((3, 4)), 1.0, ReportRules(0.8, 225.0, 1.0))
