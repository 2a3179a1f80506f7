"""Track initiation: new tracks from the detections of a tick that no track or ally took.

One target is often seen by several sensors in the same tick, so the leftover detections are
first clustered: two detections ``i, j`` of different scans are linked when they gate each other,

    d^2 = (z_i - z_j)^T (R_i + R_j)^-1 (z_i - z_j) <= gate,

and a connected cluster in which every scan gives at most one detection is one target, started
at the information-weighted mean of its detections (``kalman.fuse_measurements``). A cluster
with two detections from one scan holds several targets: each detection of its largest scan
(the first of equals) starts a track alone and the others wait for the next tick (they will be
associated to these new tracks then). Births are numbered by cluster (clusters by their first
detection), then the split clusters' seeds in order.

The compiled kernel (``estimator/kernels/initiator.py``) does it in one pass, with union-find
instead of scipy's connected components; the same births, bit for bit.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from estimator.gating import mahalanobis2, max_eig, rows, strip_pairs
from estimator.kalman import fuse_measurements
from estimator.types import Gaussians
from sim_vehicles.compiled import kernel


def _clusters(pos_m: np.ndarray, cov: np.ndarray, scan: np.ndarray, gate_chi2: float) -> np.ndarray:
    """Cluster label of each detection (connected components of the gating graph); -1 for a
    detection that waits. Split clusters' seeds are numbered after the components."""
    n = pos_m.shape[0]
    lam = max_eig(cov)
    # |dx|, |dy| <= sqrt(gate (R_i + R_j)_xx) <= sqrt(gate (lam_i + max lam)): the candidate pairs
    a, b = strip_pairs(pos_m, pos_m, np.sqrt(gate_chi2 * (lam + lam.max())))
    keep = (a < b) & (scan[a] != scan[b])
    a, b = a[keep], b[keep]
    d2, _ = mahalanobis2(rows(pos_m, a) - rows(pos_m, b), rows(cov, a) + rows(cov, b))
    a, b = a[d2 <= gate_chi2], b[d2 <= gate_chi2]
    if a.size == 0:
        return np.arange(n)
    n_comp, labels = connected_components(coo_matrix((np.ones(a.size), (a, b)), shape=(n, n)), directed=False)
    labels = labels.astype(np.int64)
    next_label = n_comp
    for comp in range(n_comp):
        members = np.flatnonzero(labels == comp)
        scans, counts = np.unique(scan[members], return_counts=True)
        if counts.max(initial=0) < 2:
            continue
        seeds = members[scan[members] == scans[np.argmax(counts)]]
        labels[members] = -1
        labels[seeds] = np.arange(next_label, next_label + seeds.size)
        next_label += seeds.size
    return labels


@kernel("estimator.kernels.initiator:births")
@np.errstate(all="ignore")  # as the kernel: inf and NaN, no warnings
def births(leftover: Gaussians, scan: np.ndarray, gate_chi2: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The new tracks' fused positions (B, 2), covariances (B, 3) and each detection's birth index
    (-1: none) from the detections ``leftover`` of scans ``scan``."""
    pos_m, cov = leftover
    member = np.full(pos_m.shape[0], -1, dtype=np.int64)
    if pos_m.shape[0] == 0:
        return np.zeros((0, 2)), np.zeros((0, 3)), member
    labels = _clusters(pos_m, cov, scan, gate_chi2)
    used = labels >= 0
    ulab, inv = np.unique(labels[used], return_inverse=True)
    z, r, _ = fuse_measurements(inv.astype(np.int64), rows(pos_m, used), rows(cov, used), ulab.size)
    member[used] = inv
    return z, r, member
