"""Compiled ``estimator.detections``: a tick's scans flattened into per-detection arrays."""

from __future__ import annotations

import numpy as np

from estimator.detections import Flattened
from estimator.kernels.base import I64, jit
from estimator.types import Detections


@jit
def flatten(scans, codes, max_abs_m):
    """``detections.flatten``, one pass over the scans and one over their detections."""
    scan_kind, scan_pos, lens, pos, payload = scans.kind, scans.sensor_pos_m, scans.lens, scans.pos_m, scans.payload
    max_abs, n_kinds, rf_code = max_abs_m, codes.n_kinds, codes.rf
    k, n_s = pos.shape[0], lens.shape[0]
    total = 0
    n_rf = 0
    for s in range(n_s):
        if not (
            0 <= scan_kind[s] < n_kinds
            and lens[s] >= 0
            and abs(scan_pos[s, 0]) <= max_abs
            and abs(scan_pos[s, 1]) <= max_abs
        ):
            total = -1
            break
        total += lens[s]
        if scan_kind[s] == rf_code:
            n_rf += 1
    if total != k:
        e = np.zeros(0, dtype=I64)
        return Flattened(
            Detections(np.zeros((0, 2)), np.zeros((0, 2)), e, e.copy(), e.copy(), e.copy()), -1, np.zeros((0, 2))
        )
    rf = np.empty((n_rf, 2))
    j = 0
    for s in range(n_s):
        if scan_kind[s] == rf_code:
            rf[j, 0], rf[j, 1] = scan_pos[s, 0], scan_pos[s, 1]
            j += 1
    o_pos = np.empty((k, 2))
    o_spos = np.empty((k, 2))
    o_scan = np.empty(k, dtype=I64)
    o_kind = np.empty(k, dtype=I64)
    o_pay = np.empty(k, dtype=I64)
    o_src = np.empty(k, dtype=I64)
    n = 0
    i = 0
    for s in range(n_s):
        sx, sy = scan_pos[s, 0], scan_pos[s, 1]
        for _ in range(lens[s]):
            x, y = pos[i, 0], pos[i, 1]
            if abs(x) <= max_abs and abs(y) <= max_abs:
                o_pos[n, 0], o_pos[n, 1] = x, y
                o_spos[n, 0], o_spos[n, 1] = sx, sy
                o_scan[n] = s
                o_kind[n] = scan_kind[s]
                p = payload[i]
                o_pay[n] = p if 0 <= p <= 3 else -1
                o_src[n] = i
                n += 1
            i += 1
    return Flattened(Detections(o_pos[:n], o_spos[:n], o_scan[:n], o_kind[:n], o_pay[:n], o_src[:n]), k - n, rf)
