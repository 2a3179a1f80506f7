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
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from estimator.gating import mahalanobis2, max_eig, rows, strip_pairs
from estimator.kalman import fuse_measurements


def cluster(pos_m: np.ndarray, cov: np.ndarray, scan: np.ndarray, gate_chi2: float) -> np.ndarray:
    """Cluster label of each detection; -1 for a detection that starts no track this tick."""
    n = pos_m.shape[0]
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    lam = max_eig(cov)
    radius = np.sqrt(gate_chi2 * (lam + lam.max()))
    a, b = strip_pairs(pos_m, pos_m, radius)
    keep = (a < b) & (scan[a] != scan[b])
    a, b = a[keep], b[keep]
    d2, _ = mahalanobis2(rows(pos_m, a) - rows(pos_m, b), rows(cov, a) + rows(cov, b))
    keep = d2 <= gate_chi2
    a, b = a[keep], b[keep]
    if a.size == 0:
        return np.arange(n)
    g = coo_matrix((np.ones(a.size), (a, b)), shape=(n, n))
    n_comp, labels = connected_components(g, directed=False)
    # conflicts: a cluster with two detections of the same scan
    key = labels.astype(np.int64) * (int(scan.max()) + 1) + scan
    ukey, kcount = np.unique(key, return_counts=True)
    bad = np.unique(ukey[kcount > 1] // (int(scan.max()) + 1))
    if bad.size == 0:
        return labels.astype(np.int64)
    labels = labels.astype(np.int64)
    next_label = n_comp
    for comp in bad:
        members = np.flatnonzero(labels == comp)
        scans, counts = np.unique(scan[members], return_counts=True)
        best_scan = scans[np.argmax(counts)]
        seeds = members[scan[members] == best_scan]
        labels[members] = -1
        labels[seeds] = np.arange(next_label, next_label + seeds.size)
        next_label += seeds.size
    return labels


def births(pos_m: np.ndarray, cov: np.ndarray, scan: np.ndarray, gate_chi2: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The new tracks' fused positions (B, 2), covariances (B, 3) and each detection's birth index (-1 none)."""
    labels = cluster(pos_m, cov, scan, gate_chi2)
    used = labels >= 0
    if not used.any():
        return np.zeros((0, 2)), np.zeros((0, 3)), np.full(pos_m.shape[0], -1, dtype=np.int64)
    ulab, inv = np.unique(labels[used], return_inverse=True)
    z, r, _ = fuse_measurements(inv, rows(pos_m, used), rows(cov, used), ulab.size)
    member = np.full(pos_m.shape[0], -1, dtype=np.int64)
    member[used] = inv
    return z, r, member
