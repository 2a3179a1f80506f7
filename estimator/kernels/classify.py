"""Compiled ``estimator.classify``: the payload update from EO reports, the RF and onboard flags."""

from __future__ import annotations

import math

import numpy as np

from estimator.kernels.base import I64, jit


@jit
def update(given, dets, cols, codes, lik):
    """``classify.update`` in place: onboard/ground flags, GCS control from RF, and the payload
    update of the tracks ``given.track`` from their detections ``given.det``."""
    track, det, kind, payload = given.track, given.det, dets.kind, dets.payload
    onboard, gcs, rf_now, logp = cols.onboard, cols.gcs, cols.rf_now, cols.logp
    eo_code, rf_code, gr_code = codes.eo, codes.rf, codes.ground_radar
    log_p, log_q, log_floor = lik.log_correct, lik.log_wrong, lik.log_floor
    m, n_cls = logp.shape
    seen = np.zeros(m, dtype=np.bool_)
    onb = np.zeros(m, dtype=np.bool_)
    counts = np.zeros((m, n_cls))
    any_eo = False
    for i in range(track.shape[0]):
        t, k, pl = track[i], kind[det[i]], payload[det[i]]
        seen[t] = True
        if k != gr_code:
            onb[t] = True
        if k == eo_code and pl >= 0:
            counts[t, pl] += 1.0
            any_eo = True
        if k == rf_code:
            gcs[t] = True
            rf_now[t] = True
    for t in range(m):
        if seen[t]:
            onboard[t] = onb[t]
    if not any_eo:
        return
    for t in range(m):
        n = 0.0
        for c in range(n_cls):
            n += counts[t, c]
        if n == 0.0:  # no report: the update is the identity
            continue
        hi = -np.inf
        for c in range(n_cls):
            logp[t, c] = logp[t, c] + counts[t, c] * log_p + (n - counts[t, c]) * log_q
            hi = max(hi, logp[t, c])
        total = 0.0
        for c in range(n_cls):
            logp[t, c] -= hi
            total += math.exp(logp[t, c])
        lt = math.log(total)
        total = 0.0
        for c in range(n_cls):  # normalise, floor, normalise again
            logp[t, c] = max(logp[t, c] - lt, log_floor)
            total += math.exp(logp[t, c])
        lt = math.log(total)
        for c in range(n_cls):
            logp[t, c] -= lt


@jit
def payload_of(prob, confident_prob):
    """``classify.payload_of``: the most probable class of each row of ``prob`` (M, C) (the first
    of equals), -1 where its probability is below ``confident_prob``."""
    out = np.empty(prob.shape[0], dtype=I64)
    for m in range(prob.shape[0]):
        best = 0
        for c in range(1, prob.shape[1]):
            if prob[m, c] > prob[m, best]:
                best = c
        out[m] = best if prob[m, best] >= confident_prob else -1
    return out
