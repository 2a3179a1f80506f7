"""Track initiation: new tracks from the detections of a tick that no track or ally took.

One target is often seen by several sensors in the same tick, so the leftover detections are
first clustered: two detections of different scans are linked when they gate each other
(``d^2 <= gate`` under ``R_i + R_j``), and a connected cluster in which every scan gives at
most one detection is one target, started at the information-weighted mean of its detections
(``kalman.fuse_measurements``). A cluster with two detections from one scan holds several
targets: each detection of its largest scan starts a track alone and the others wait for the
next tick (they will be associated to these new tracks then).
"""

from __future__ import annotations

import numpy as np

from estimator import kernels


def births(pos_m: np.ndarray, cov: np.ndarray, scan: np.ndarray, gate_chi2: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The new tracks' fused positions (B, 2), covariances (B, 3) and each detection's birth index
    (-1 none). One compiled pass (``kernels.birth_clusters``): the pair search, the clusters
    (connected components, numbered by their first detection), the split of clusters with two
    detections of one scan, and the fusion."""
    f = np.ascontiguousarray
    return kernels.birth_clusters(f(pos_m, dtype=float).reshape(-1, 2), f(cov, dtype=float).reshape(-1, 3),
                                  f(scan, dtype=np.int64), float(gate_chi2))
