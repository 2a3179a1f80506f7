"""Classification of tracks: the payload class from EO reports, and GCS control from RF.

Payload: a small Bayesian update per track over the four classes (0 safe, 1 unknown,
2 moderate, 3 dangerous), starting uniform. An EO report of class ``c`` has likelihood
``p`` for the true class ``c`` and ``(1 - p)/3`` for each other class (``p`` =
``payload_correct_prob``), so after ``n`` reports of which ``n_c`` said ``c``

    ln P(c) <- ln P(c) + n_c ln p + (n - n_c) ln ((1 - p)/3),   then normalised,

and agreeing reports accumulate; a wrong report (a detection given to the wrong track) is
outvoted instead of overwriting the class. Probabilities are floored at 1e-6 (and normalised
again) so that a track can always change its mind. The reported ``payload`` is the most probable
class once its probability reaches ``payload_confident_prob``, -1 (unknown) before.

GCS control: a track that has been given an RF detection is GCS-controlled (``g = 1``) from then
on (RF sensors only hear drones flown by a GCS; the flag is kept, not decayed). A track whose
detections of a tick are all ground radar's is not ``onboard`` (seen by the drones' sensors).

The compiled kernels are in ``estimator/kernels/classify.py``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from estimator.types import N_CLASSES, Detections, SensorCodes, Updates
from sim_vehicles.compiled import kernel

PROB_FLOOR = 1e-6


class Likelihoods(NamedTuple):
    """``ln p`` of a correct report, ``ln (1 - p)/3`` of each wrong one, and the log floor."""

    log_correct: float
    log_wrong: float
    log_floor: float


def prior(n: int) -> np.ndarray:
    """Uniform log-probabilities, (n, 4)."""
    return np.full((n, N_CLASSES), -np.log(N_CLASSES))


def log_likelihoods(correct_prob: float) -> Likelihoods:
    """The ``Likelihoods`` of EO reports that are right with probability ``correct_prob``."""
    return Likelihoods(
        float(np.log(correct_prob)),
        float(np.log((1.0 - correct_prob) / (N_CLASSES - 1) + 1e-300)),
        float(np.log(PROB_FLOOR)),
    )


def _sum_classes(a: np.ndarray) -> np.ndarray:
    """Each row's sum over the classes, left to right (the compiled loop's order; numpy's
    reduction groups the terms differently)."""
    out = a[:, 0]
    for c in range(1, a.shape[1]):
        out = out + a[:, c]
    return out


@kernel("estimator.kernels.classify:update")
@np.errstate(all="ignore")  # as the kernel: inf and NaN, no warnings
def update(given: Updates, dets: Detections, cols: np.ndarray, codes: SensorCodes, lik: Likelihoods) -> None:
    """The tracks ``given.track`` seen by the detections ``given.det``, in place in their records
    ``cols`` (``types.TRACK_DTYPE``): the onboard flag of every track seen, GCS control (and
    ``rf_now``) from RF detections, the payload update from EO reports (tracks without a report
    keep their probabilities bit for bit)."""
    m = cols.shape[0]
    track, kind, payload = given.track, dets.kind[given.det], dets.payload[given.det]
    seen = np.bincount(track, minlength=m) > 0
    onboard = np.bincount(track, weights=kind != codes.ground_radar, minlength=m) > 0
    cols["onboard"][seen] = onboard[seen]
    rf = kind == codes.rf
    cols["gcs"][track[rf]] = True
    cols["rf_now"][track[rf]] = True
    eo = (kind == codes.eo) & (payload >= 0)
    counts = np.bincount(track[eo] * N_CLASSES + payload[eo], minlength=m * N_CLASSES).reshape(m, N_CLASSES)
    counts = counts.astype(float)
    n = _sum_classes(counts)[:, None]
    upd = np.flatnonzero(n[:, 0] > 0)
    logp = cols["logp"][upd] + counts[upd] * lik.log_correct + (n[upd] - counts[upd]) * lik.log_wrong
    logp -= logp.max(axis=1, keepdims=True)
    logp -= np.log(_sum_classes(np.exp(logp)))[:, None]
    logp = np.maximum(logp, lik.log_floor)
    logp -= np.log(_sum_classes(np.exp(logp)))[:, None]
    cols["logp"][upd] = logp


@kernel("estimator.kernels.classify:payload_of")
def payload_of(prob: np.ndarray, confident_prob: float) -> np.ndarray:
    """The most probable class of each row of ``prob`` (M, 4) (the first of equals), -1 where its
    probability is below ``confident_prob``."""
    best = np.argmax(prob, axis=1)
    conf = np.take_along_axis(prob, best[:, None], axis=1)[:, 0]
    return np.where(conf >= confident_prob, best, -1).astype(np.int64)
