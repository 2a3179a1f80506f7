"""Track initiation: the compiled clustering and fusion agree with the array formulation of the
algorithm (scipy's connected components), on crowded and sparse scenes."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from estimator import initiator
from estimator.gating import mahalanobis2, max_eig, rows, strip_pairs
from estimator.kalman import fuse_measurements


def _reference(pos_m, cov, scan, gate_chi2):
    """The array code the kernel replaced: link detections of different scans that gate each other,
    connected components, split the clusters with two detections of one scan, fuse."""
    n = pos_m.shape[0]
    if n == 0:
        return np.zeros((0, 2)), np.zeros((0, 3)), np.zeros(0, dtype=np.int64)
    lam = max_eig(cov)
    radius = np.sqrt(gate_chi2 * (lam + lam.max()))
    a, b = strip_pairs(pos_m, pos_m, radius)
    keep = (a < b) & (scan[a] != scan[b])
    a, b = a[keep], b[keep]
    d2, _ = mahalanobis2(rows(pos_m, a) - rows(pos_m, b), rows(cov, a) + rows(cov, b))
    a, b = a[d2 <= gate_chi2], b[d2 <= gate_chi2]
    if a.size == 0:
        labels = np.arange(n)
    else:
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
    used = labels >= 0
    member = np.full(n, -1, dtype=np.int64)
    if not used.any():
        return np.zeros((0, 2)), np.zeros((0, 3)), member
    ulab, inv = np.unique(labels[used], return_inverse=True)
    z, r, _ = fuse_measurements(inv, rows(pos_m, used), rows(cov, used), ulab.size)
    member[used] = inv
    return z, r, member


@settings(max_examples=150, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(0, 80), n_scans=st.integers(1, 6),
       extent=st.floats(5.0, 2000.0), spread=st.floats(0.5, 400.0))
def test_births_equal_the_array_formulation(seed, n, n_scans, extent, spread):
    rng = np.random.default_rng(seed)
    pos = rng.uniform(0, extent, (n, 2))
    a, c = rng.uniform(0.1, spread, n), rng.uniform(0.1, spread, n)
    cov = np.stack((a, rng.uniform(-0.9, 0.9, n) * np.sqrt(a * c), c), axis=1)
    scan = np.sort(rng.integers(0, n_scans, n))
    got, want = initiator.births(pos, cov, scan, 16.0), _reference(pos, cov, scan, 16.0)
    np.testing.assert_array_equal(got[2], want[2])
    np.testing.assert_array_equal(got[0], want[0])
    np.testing.assert_array_equal(got[1], want[1])


def test_a_cluster_with_two_detections_of_one_scan_starts_one_track_per_detection_of_its_largest_scan():
    # scan 0 sees two targets 3 m apart, scan 1 sees one detection between them: one cluster
    pos = np.array([[0.0, 0.0], [3.0, 0.0], [1.5, 0.0], [100.0, 100.0]])
    cov = np.tile([4.0, 0.0, 4.0], (4, 1))
    z, r, member = initiator.births(pos, cov, np.array([0, 0, 1, 1]), 16.0)
    assert member.tolist() == [1, 2, -1, 0]  # the far detection is its own cluster, numbered first
    np.testing.assert_allclose(z, pos[[3, 0, 1]], atol=1e-9)
