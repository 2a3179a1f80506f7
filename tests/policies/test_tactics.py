"""Tactics on hand-worked cases: intercept times, closest, threat-weighted assignment."""

import numpy as np
import pytest

from policies.tactics import Tactic, closest, intercept_time, threat, threat_value
from policies.tracks import TrackArrays

P_RA = (0.0, 0.0)


def tracks(pos, vel=None, payload=None, rf=None):
    pos = np.asarray(pos, dtype=float).reshape(-1, 2)
    k = pos.shape[0]
    return TrackArrays(
        ids=np.arange(100, 100 + k),
        pos_m=pos,
        vel_m_s=np.zeros((k, 2)) if vel is None else np.asarray(vel, dtype=float).reshape(-1, 2),
        payload=np.full(k, -1) if payload is None else np.asarray(payload),
        gcs_controlled=np.zeros(k, dtype=bool) if rf is None else np.asarray(rf),
    )


@pytest.mark.parametrize(
    "rel, vel, expected",
    [
        ((100.0, 0.0), (0.0, 0.0), 10.0),  # stationary target 100 m away at 10 m/s
        ((150.0, 0.0), (-5.0, 0.0), 10.0),  # head-on: closing at 15 m/s
        ((50.0, 0.0), (5.0, 0.0), 10.0),  # running away: closing at 5 m/s
        ((0.0, 0.0), (3.0, 0.0), 0.0),  # already there
        ((30.0, 0.0), (0.0, 8.0), 5.0),  # crossing: |(30, 8t)| = 10 t  ->  t = 5
    ],
)
def test_intercept_time_hand_worked(rel, vel, expected):
    assert intercept_time(np.array([rel]), np.array([vel]), 10.0)[0] == pytest.approx(expected)


def test_intercept_time_faster_target_running_away_is_infinite():
    assert np.isinf(intercept_time(np.array([[10.0, 0.0]]), np.array([[12.0, 0.0]]), 10.0)[0])


def test_closest_picks_the_nearest_track_per_drone():
    allies = np.array([[0.0, 0.0], [100.0, 0.0], [50.0, 50.0]])
    tr = tracks([[90.0, 0.0], [-20.0, 0.0]])
    rows = closest(allies, np.array([True, True, False]), tr)
    assert rows.tolist() == [1, 0, -1]


def test_closest_without_tracks_assigns_nothing():
    assert closest(np.zeros((2, 2)), np.ones(2, dtype=bool), TrackArrays.empty()).tolist() == [-1, -1]


def assign(allies, tr, **kw):
    return threat(
        np.asarray(allies, dtype=float),
        np.ones(len(allies), dtype=bool),
        tr,
        speed_m_s=10.0,
        p_ra_m=P_RA,
        r_ra_m=100.0,
        **kw,
    )


def test_threat_covers_every_track_before_doubling_up():
    # two drones near track 0; closest would send both there, threat covers both tracks
    allies = [[1000.0, 0.0], [1010.0, 0.0]]
    tr = tracks([[1100.0, 0.0], [-1500.0, 0.0]], vel=[[-5.0, 0.0], [5.0, 0.0]])
    rows = assign(allies, tr)
    assert sorted(rows.tolist()) == [0, 1]
    assert closest(np.asarray(allies), np.ones(2, dtype=bool), tr).tolist() == [0, 0]


def test_threat_doubles_up_on_the_worst_threat():
    # three drones, two tracks: the third drone goes to the dangerous, closer-to-the-area track
    allies = [[0.0, 500.0], [0.0, -500.0], [0.0, 0.0]]
    tr = tracks([[0.0, 1500.0], [0.0, -1500.0]], vel=[[0.0, -5.0], [0.0, 5.0]], payload=[0, 3])
    rows = assign(allies, tr)
    assert rows[0] == 0 and rows[1] == 1  # each covered by its nearest drone
    assert rows[2] == 1  # the spare one doubles up on the dangerous one


def test_threat_with_fewer_drones_covers_the_most_threatening_track():
    # one drone: a dangerous track far away beats a safe one nearby, equally far from the area
    tr = tracks([[1500.0, 0.0], [-1500.0, 0.0]], vel=[[-5.0, 0.0], [5.0, 0.0]], payload=[0, 3])
    assert assign([[1400.0, 0.0]], tr).tolist() == [1]


def test_threat_value_hand_worked():
    tr = tracks([[1100.0, 0.0]], vel=[[-10.0, 0.0]], payload=[3])
    value, tta = threat_value(tr, P_RA, 100.0)
    assert tta[0] == pytest.approx(100.0)  # 1000 m to the area's edge at 10 m/s
    assert value[0] == pytest.approx(4.0 * (1.0 + 300.0 / 100.0))


def test_tactic_hysteresis_keeps_a_drone_on_its_target():
    tac = Tactic("threat", 10.0, P_RA, 100.0)
    allies = np.array([[0.0, 0.0]])
    ok = np.ones(1, dtype=bool)
    tr = tracks([[1000.0, 0.0], [0.0, 1000.0]], vel=[[-5.0, 0.0], [0.0, -5.0]])
    first = tac.assign(allies, ok, tr)[0]
    # the other track becomes marginally better (5 s): hysteresis (20 s) keeps the current target
    moved = tracks([[1000.0, 0.0], [0.0, 1000.0]], vel=[[-5.0, 0.0], [0.0, -5.0]])
    other = 1 - first
    moved.pos_m[other] *= 0.97
    assert tac.assign(allies, ok, moved)[0] == first
