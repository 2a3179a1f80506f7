"""Sensor models of Section V-C: field of view, range, detection probability, noise h(dp)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim_vehicles.sensors import DRONE_RADAR, EO, GROUND_RADAR, RF, TRUTH_ALLY, TRUTH_CLUTTER, TRUTH_ENEMY
from tests.sim_vehicles.conftest import build_world, still

GR = np.array([2000.0, 3000.0])


def rows(w, kind):
    return np.flatnonzero(w.sensors.kind[w.detections.det_sensor] == kind)


def gr_world(enemy_pos, gr_heading=0.0, **kw):
    # the ally stays far from every target, its radar off, so that only the ground radar and RF see them
    w = build_world([(3000.0, 300.0)], enemy_pos, gr_heading=gr_heading, **kw)
    w.allies.radar_on[:] = False
    return w


def gr_hits(w, n_ticks):
    act = still(w)
    act.radar_on[:] = False
    out = []
    for _ in range(n_ticks):
        w.step(act)
        d = w.detections
        k = rows(w, GROUND_RADAR)
        out.append(d.truth_index[k[d.truth_kind[k] == TRUTH_ENEMY]])
    return out


def test_ground_radar_field_of_view_and_range():
    # radar at (2000, 3000) looking east (heading 0), field of view pi/2, range 3000
    targets = [
        GR + [1000.0, 0.0],  # on the boresight: seen
        GR + [1000.0, 990.0],  # 44.7 deg: seen
        GR + [1000.0, 1010.0],  # 45.3 deg: outside the field of view
        GR + [2999.0, 0.0],  # within range
        GR + [3001.0, 0.0],  # beyond range
        GR + [-1000.0, 0.0],  # behind
    ]
    w = gr_world(targets, params={"pr_gr": 1.0, "pr_dr": 1.0, "pr_eo": 1.0, "pr_rf": 1.0})
    w.set_state(gr_heading_rad=np.array([0.0]))
    d = w.detections
    k = rows(w, GROUND_RADAR)
    seen = sorted(d.truth_index[k[d.truth_kind[k] == TRUTH_ENEMY]].tolist())
    assert seen == [0, 1, 3]


def test_ground_radar_rotates_with_its_action():
    w = gr_world([GR + [0.0, 1000.0]], params={"pr_gr": 1.0})  # due north
    w.set_state(gr_heading_rad=np.array([0.0]))
    act = still(w)
    act.gr_rate[:] = 1.0
    seen = []
    for _ in range(12):
        w.step(act)
        seen.append(len(rows(w, GROUND_RADAR)) > 0)
    # heading after k ticks: 0.2 k; the target at pi/2 is in view once 0.2 k >= pi/2 - pi/4
    first = seen.index(True) + 1
    assert first == math.ceil((math.pi / 4) / 0.2)
    assert w.gr_heading_rad[0] == pytest.approx(12 * 0.2)


def test_detection_probability():
    n = 300
    targets = GR + np.column_stack((np.linspace(900, 2500, n), np.full(n, -600.0)))  # clear of the area
    w = gr_world(targets, params={"pr_gr": 0.95})
    hits = gr_hits(w, 20)
    rate = sum(len(h) for h in hits) / (20 * n)
    assert abs(rate - 0.95) < 4 * math.sqrt(0.95 * 0.05 / (20 * n))


def test_noise_matches_h():
    # target 1000 m east of the radar: along-track error uniform +-d_DE/2 = +-5 m (var 100/12),
    # cross-track error uniform +-|dp| d_AE / 2 (var (1000 pi/180)^2 / 12)
    n = 200
    targets = np.repeat((GR + [1000.0, 0.0])[None], n, axis=0)
    w = gr_world(targets, params={"pr_gr": 1.0})
    w.set_state(gr_heading_rad=np.array([0.0]))
    act = still(w)
    act.gr_rate[:] = 0.0
    act.radar_on[:] = False
    errs = []
    for _ in range(20):
        w.set_state(gr_heading_rad=np.array([0.0]))  # keep looking east; the targets do not move
        d = w.detections
        k = rows(w, GROUND_RADAR)
        k = k[d.truth_kind[k] == TRUTH_ENEMY]
        errs.append(d.det_pos_m[k] - (GR + [1000.0, 0.0]))
    e = np.concatenate(errs)
    along, across = e[:, 0], -e[:, 1]
    assert np.abs(along).max() <= 5.0 + 1e-9
    assert np.abs(across).max() <= 1000 * math.pi / 180 / 2 + 1e-9
    assert along.var() == pytest.approx(100 / 12, rel=0.1)
    assert across.var() == pytest.approx((1000 * math.pi / 180) ** 2 / 12, rel=0.1)
    assert abs(along.mean()) < 0.2 and abs(across.mean()) < 0.5


def test_rf_sees_only_gcs_controlled_enemies_and_is_omnidirectional():
    ally = np.array([3000.0, 300.0])
    targets = [ally + [0.0, 1500.0], ally + [0.0, -1500.0], ally + [1999.0, 0.0], ally + [2001.0, 0.0]]
    w = build_world([ally], targets, controlled=[True, False, True, True], params={"pr_rf": 1.0})
    d = w.detections
    k = rows(w, RF)
    assert sorted(d.truth_index[k].tolist()) == [0, 2]
    assert (d.truth_kind[k] == TRUTH_ENEMY).all()


def test_drone_radar_and_eo_see_allies_and_enemies_but_not_themselves():
    a0 = np.array([1000.0, 1000.0])
    w = build_world(
        [a0, a0 + [200.0, 0.0]], [a0 + [100.0, 10.0]], heading=[0.0, math.pi], params={"pr_dr": 1.0, "pr_eo": 1.0}
    )
    d = w.detections
    for kind in (DRONE_RADAR, EO):
        k = rows(w, kind)
        causes = {(int(w.sensors.owner[d.det_sensor[i]]), int(d.truth_kind[i]), int(d.truth_index[i])) for i in k}
        assert (0, TRUTH_ALLY, 1) in causes and (1, TRUTH_ALLY, 0) in causes
        assert (0, TRUTH_ENEMY, 0) in causes and (1, TRUTH_ENEMY, 0) in causes
        assert not any(o == idx and tk == TRUTH_ALLY for o, tk, idx in causes)


def test_eo_field_of_view_follows_heading_plus_eo_angle_and_identifies_payload():
    a0 = np.array([1000.0, 1000.0])
    # targets north at 100 m (payload range) and 200 m (detected, not identified)
    w = build_world(
        [a0], [a0 + [0.0, 100.0], a0 + [0.0, 200.0]], payload=[2, 3], heading=[0.0], params={"pr_eo": 1.0, "pr_dr": 1.0}
    )
    assert len(rows(w, EO)) == 0  # EO looks east (heading 0, EO angle 0), the targets are north
    w.allies.eo_rad[:] = math.pi / 2
    w.set_state()
    d = w.detections
    k = rows(w, EO)
    got = dict(zip(d.truth_index[k].tolist(), d.det_payload[k].tolist()))
    assert got == {0: 2, 1: -1}
    # the drone radar follows the heading alone (east): it sees neither
    assert len(rows(w, DRONE_RADAR)) == 0


def test_dead_drones_are_not_seen_and_do_not_sense():
    a0 = np.array([1000.0, 1000.0])
    w = build_world([a0, a0 + [100.0, 0.0]], [a0 + [50.0, 0.0]], params={"pr_dr": 1.0, "pr_eo": 1.0})
    w.allies.functional[1] = False
    w.set_state()
    d = w.detections
    assert not ((d.truth_kind == TRUTH_ALLY) & (d.truth_index == 1)).any()
    assert not (w.sensors.owner[d.det_sensor] == 1).any()


def test_clutter_rate():
    w = gr_world(
        [(3000.0, 5800.0)], params={"clutter_per_scan": 2.0, "pr_gr": 0.0, "pr_rf": 0.0, "pr_eo": 0.0, "pr_dr": 0.0}
    )
    counts = []
    for _ in range(300):
        w.step(still(w))
        counts.append(int((w.detections.truth_kind == TRUTH_CLUTTER).sum()))
    n_scans = int(w.detections.sensor_active.sum())
    assert np.mean(counts) / n_scans == pytest.approx(2.0, rel=0.1)


def test_scans_match_design_format():
    w = build_world([(1000.0, 1000.0)], [(1100.0, 1000.0)], params={"pr_dr": 1.0})
    scans = list(w.detections.scans())
    assert {s["sensor_kind"] for s in scans} <= {"ground_radar", "drone_radar", "eo", "rf"}
    dr = next(s for s in scans if s["sensor_id"] == "dr-1")
    assert set(dr) == {"t", "sensor_id", "sensor_kind", "sensor_pos", "detections"}
    assert dr["detections"] and set(dr["detections"][0]) <= {"pos", "payload"}
    assert len(list(w.detections.truth_records())) == len(scans)
