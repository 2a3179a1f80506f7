"""The per-track payload classification (Bayesian update of EO reports) and the RF/onboard flags."""

from __future__ import annotations

import numpy as np

from estimator import classify
from estimator.tracker import EO_CODE, GR_CODE, RF_CODE
from estimator.types import SENSOR_CODES, Detections, Updates, new_tracks
from sim_vehicles.scans import KIND_CODES

RADAR = KIND_CODES["drone_radar"]


def _run(track, kind, payload, m, p=0.7):
    cols = new_tracks(np.arange(m), 0.0, classify.prior(m))
    # each report is a detection of its own (``det`` indexes ``kind`` and ``payload``), in reverse order
    det = np.arange(len(track))[::-1].copy()
    k = len(track)
    dets = Detections(
        np.zeros((k, 2)),
        np.zeros((k, 2)),
        np.zeros(k, dtype=np.int64),
        np.array(kind, dtype=np.int64)[det],
        np.array(payload, dtype=np.int64)[det],
        np.arange(k),
    )
    given = Updates(det, np.array(track, dtype=np.int64))
    classify.update(given, dets, cols, SENSOR_CODES, classify.log_likelihoods(p))
    return cols["onboard"], cols["gcs"], cols["rf_now"], cols["logp"]


def test_agreeing_reports_accumulate_and_are_normalised():
    p = 0.7
    _, _, _, logp = _run([0, 0, 0, 1], [EO_CODE] * 4, [2, 2, 2, 1], 3, p)
    q = (1 - p) / 3
    want = np.array([q**3, q**3, p**3, q**3])
    np.testing.assert_allclose(np.exp(logp[0]), want / want.sum(), rtol=1e-12)
    np.testing.assert_allclose(np.exp(logp[1]), [q, p, q, q] / np.sum([q, p, q, q]), rtol=1e-12)
    np.testing.assert_allclose(np.exp(logp[2]), 0.25, rtol=1e-12)  # no report: still uniform
    payload = classify.payload_of(np.exp(logp), 0.9)
    assert payload.tolist() == [2, -1, -1]  # one report of 0.7 is not confident


def test_a_wrong_report_is_outvoted_and_the_floor_keeps_every_class_possible():
    _, _, _, logp = _run([0] * 40 + [0], [EO_CODE] * 41, [3] * 40 + [0], 1, 0.9)
    prob = np.exp(logp[0])
    assert prob.argmax() == 3
    assert prob.min() >= classify.PROB_FLOOR * 0.99
    np.testing.assert_allclose(prob.sum(), 1.0, rtol=1e-12)


def test_rf_marks_gcs_control_and_ground_radar_alone_is_not_onboard():
    onboard, gcs, rf_now, logp = _run([0, 1, 2], [RF_CODE, GR_CODE, RADAR], [-1, -1, -1], 4)
    assert gcs.tolist() == [True, False, False, False] and rf_now.tolist() == gcs.tolist()
    assert onboard.tolist() == [True, False, True, False]
    np.testing.assert_allclose(np.exp(logp), 0.25)  # no EO report: payloads untouched
