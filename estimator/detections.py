"""A tick's scans as one batch of detections: per-detection arrays, scans in order.

The input is a ``ScanList``'s flat arrays (``ScanArrays``: per scan its sensor kind code, sensor
position and number of detections; per detection its position and payload). The scans are
checked first (a kind outside the table, a sensor position out of bounds, a negative length,
lengths that do not add up: the whole input is malformed, and the tracker takes its checking
path); then every detection with a coordinate beyond ``max_abs_m`` (or NaN) is dropped and
counted, and payloads outside 0..3 become -1 (none). The compiled kernel is in
``estimator/kernels/detections.py``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from estimator.types import Detections, SensorCodes, no_detections
from sim_vehicles.compiled import kernel


class ScanArrays(NamedTuple):
    """The scans of a tick as flat arrays (``ScanList.flat``)."""

    kind: np.ndarray  # (S,) int64 sensor kind codes
    sensor_pos_m: np.ndarray  # (S, 2)
    lens: np.ndarray  # (S,) int64 detections of each scan
    pos_m: np.ndarray  # (K, 2) the detections, scan after scan
    payload: np.ndarray  # (K,) int64


class Flattened(NamedTuple):
    """``flatten``'s result: the detections kept, how many were dropped (-1: malformed scans), and
    the RF sensors' positions (one per RF scan, in order)."""

    dets: Detections
    n_bad: int
    rf_sensor_pos_m: np.ndarray  # (R, 2)


@kernel("estimator.kernels.detections:flatten")
def flatten(scans: ScanArrays, codes: SensorCodes, max_abs_m: float) -> Flattened:
    """The detections of well-formed ``scans`` within ``max_abs_m`` in both coordinates."""
    kind, spos, lens, pos, payload = scans
    ok_scans = (kind >= 0) & (kind < codes.n_kinds) & (lens >= 0) & (np.abs(spos) <= max_abs_m).all(axis=1)
    if not ok_scans.all() or lens.sum() != pos.shape[0]:
        return Flattened(no_detections(), -1, np.zeros((0, 2)))
    scan = np.repeat(np.arange(kind.shape[0]), lens)
    src = np.flatnonzero((np.abs(pos) <= max_abs_m).all(axis=1))
    scan = scan[src]
    payload = np.where((payload >= 0) & (payload <= 3), payload, -1)
    dets = Detections(pos[src], spos[scan], scan, kind[scan], payload[src], src)
    return Flattened(dets, pos.shape[0] - src.size, spos[kind == codes.rf])
