"""Track initiation: the compiled clustering and fusion agree bit for bit with the readable form
(scipy's connected components), on crowded and sparse scenes."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from estimator import initiator
from estimator.types import Gaussians


@settings(max_examples=150, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    n=st.integers(0, 80),
    n_scans=st.integers(1, 6),
    extent=st.floats(5.0, 2000.0),
    spread=st.floats(0.5, 400.0),
)
def test_the_compiled_births_equal_the_readable_ones(seed, n, n_scans, extent, spread):
    rng = np.random.default_rng(seed)
    pos = rng.uniform(0, extent, (n, 2))
    a, c = rng.uniform(0.1, spread, n), rng.uniform(0.1, spread, n)
    cov = np.stack((a, rng.uniform(-0.9, 0.9, n) * np.sqrt(a * c), c), axis=1)
    scan = np.sort(rng.integers(0, n_scans, n))
    leftover = Gaussians(pos, np.ascontiguousarray(cov))
    got, want = initiator.births.compiled()(leftover, scan, 16.0), initiator.births.reference(leftover, scan, 16.0)
    np.testing.assert_array_equal(got[2], want[2])
    np.testing.assert_array_equal(got[0], want[0])
    np.testing.assert_array_equal(got[1], want[1])


def test_a_cluster_with_two_detections_of_one_scan_starts_one_track_per_detection_of_its_largest_scan():
    # scan 0 sees two targets 3 m apart, scan 1 sees one detection between them: one cluster
    pos = np.array([[0.0, 0.0], [3.0, 0.0], [1.5, 0.0], [100.0, 100.0]])
    cov = np.tile([4.0, 0.0, 4.0], (4, 1))
    z, r, member = initiator.births(Gaussians(pos, cov), np.array([0, 0, 1, 1]), 16.0)
    assert member.tolist() == [1, 2, -1, 0]  # the far detection is its own cluster, numbered first
    np.testing.assert_allclose(z, pos[[3, 0, 1]], atol=1e-9)
