"""The track-watching pseudo-human operator of the decoy family (``policies.watch_operator``)."""

import numpy as np

from policies.supervision import NO_TARGET, Supervisor
from policies.tracks import TrackArrays
from policies.watch_operator import WatchOperator, WatchParams
from sim_vehicles.params import WorldParams


def _tracks(ids, pos):
    k = len(ids)
    return TrackArrays(
        ids=np.asarray(ids, dtype=np.int64),
        pos_m=np.asarray(pos, dtype=float).reshape(k, 2),
        vel_m_s=np.zeros((k, 2)),
        payload=np.full(k, -1, dtype=np.int64),
        gcs_controlled=np.zeros(k, dtype=bool),
    )


def test_it_sends_the_nearest_drones_after_a_track_closing_on_the_area_and_not_after_loiterers():
    """Track 7 flies at the area at 5 m/s from the east; track 8 loiters 350 m west; track 9 runs
    away. After a whole window of closing, the two drones nearest track 7 are assigned to it and
    nobody to the others; once 7 is gone they are handed back to the tactics layer."""
    prm = WorldParams()
    area = np.asarray(prm.p_ra_m, dtype=float)
    op, sup = WatchOperator(prm, WatchParams(every_ticks=5, window_s=30.0)), Supervisor(4)
    allies = area + np.array([[50.0, 0.0], [-300.0, 0.0], [200.0, 10.0], [0.0, -400.0]])
    assigned_at = None
    for tick in range(1, 80):
        t = float(tick)
        tracks = _tracks(
            [7, 8, 9],
            [area + [1200.0 - 5.0 * t, 0.0], area + [-350.0, 0.0], area + [0.0, 800.0 + 6.0 * t]],
        )
        op.apply(tick, t, allies, tracks, sup)
        if assigned_at is None and (sup.orders.target_id != NO_TARGET).any():
            assigned_at = tick
    assert assigned_at is not None and assigned_at >= 31  # not before a whole window was seen
    assert sup.orders.target_id.tolist() == [7, NO_TARGET, 7, NO_TARGET]  # drones 0 and 2 are the nearest
    op.apply(80, 80.0, allies, _tracks([8, 9], [area + [-350.0, 0.0], area + [0.0, 1300.0]]), sup)
    assert (sup.orders.target_id == NO_TARGET).all() and op.assigned == {}


def test_it_knows_nothing_but_tracks_a_track_inside_the_guard_or_new_is_not_inbound():
    prm = WorldParams()
    area = np.asarray(prm.p_ra_m, dtype=float)
    op, sup = WatchOperator(prm), Supervisor(2)
    allies = area + np.array([[0.0, 0.0], [10.0, 0.0]])
    for tick in range(1, 40):  # closing, but already inside the guard distance of the area's edge
        op.apply(tick, float(tick), allies, _tracks([3], [area + [240.0 - 1.0 * tick, 0.0]]), sup)
    assert (sup.orders.target_id == NO_TARGET).all()
    op.reset()
    for tick in range(1, int(op.prm.window_s) - 1):  # closing fast, but seen for less than a window
        op.apply(tick, float(tick), allies, _tracks([4], [area + [1500.0 - 8.0 * tick, 0.0]]), sup)
    assert (sup.orders.target_id == NO_TARGET).all()
