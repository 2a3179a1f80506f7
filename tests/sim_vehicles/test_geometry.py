"""``geometry.within`` is ``np.hypot(dx, dy) <= r`` exactly, without computing hypot everywhere."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from sim_vehicles.geometry import within

finite = st.floats(-1e6, 1e6, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(finite, finite), min_size=1, max_size=40), st.floats(0.0, 2e3), st.integers(0, 2**32 - 1))
def test_within_is_hypot_compared(pairs, r, seed):
    d = np.array(pairs, dtype=float)
    rng = np.random.default_rng(seed)
    # points on the circle and one ulp either side of it, where the shortcut must hand over to hypot
    ang = rng.uniform(-np.pi, np.pi, 20)
    ring = np.stack((r * np.cos(ang), r * np.sin(ang)), axis=1)
    d = np.concatenate((d, ring, np.nextafter(ring, np.inf), np.nextafter(ring, -np.inf), [[r, 0.0], [0.0, -r]]))
    dx, dy = d[:, 0].reshape(-1, 1), d[:, 1].reshape(-1, 1)
    assert np.array_equal(within(dx, dy, r), np.hypot(dx, dy) <= r)


def test_within_handles_non_finite_values():
    dx = np.array([np.nan, np.inf, -np.inf, 1.0, np.nan, 0.0])
    dy = np.array([0.0, 0.0, np.nan, np.inf, np.inf, 0.0])
    for r in (0.0, 3.0, np.inf):
        assert np.array_equal(within(dx, dy, r), np.hypot(dx, dy) <= r)
