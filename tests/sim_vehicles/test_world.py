"""The equations of the paper's Section V on hand-worked cases."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim_vehicles.scenario import load_scenario
from sim_vehicles.world import World
from tests.sim_vehicles.conftest import still

RA = (3000.0, 3000.0)
FAR = (3000.0, 5500.0)  # 2500 m north of the restricted area


def test_movement_by_speed_ratio_and_moving_angle(make_world):
    w = make_world([(1000.0, 1000.0)], [FAR])
    act = still(w)
    act.speed_ratio[:] = 0.5
    act.move_angle_rad[:] = math.pi / 3
    w.step(act)
    # p_{t+1} = p_t + v_max * u_SR * [cos u_MA, sin u_MA] = (1000 + 2.5, 1000 + 4.330127)
    np.testing.assert_allclose(w.allies.pos_m[0], [1002.5, 1000.0 + 5.0 * math.sqrt(3) / 2], atol=1e-12)


def test_speed_ratio_is_clipped_and_nan_is_hold(make_world):
    w = make_world([(1000.0, 1000.0), (1200.0, 1000.0)], [FAR])
    act = still(w)
    act.speed_ratio[:] = [7.0, np.nan]
    act.move_angle_rad[:] = [0.0, np.nan]
    w.step(act)
    np.testing.assert_allclose(w.allies.pos_m, [[1010.0, 1000.0], [1200.0, 1000.0]])


def test_heading_rate_and_wrap(make_world):
    w = make_world([(1000.0, 1000.0)], [FAR], heading=[math.pi - 0.1])
    act = still(w)
    act.heading_rate[:] = 1.0
    w.step(act)
    # phi + v_AS = pi - 0.1 + 0.2 = pi + 0.1 -> wrapped to -pi + 0.1
    assert w.allies.heading_rad[0] == pytest.approx(-math.pi + 0.1)


def test_eo_angle_is_clamped_and_can_come_back(make_world):
    w = make_world([(1000.0, 1000.0)], [FAR])
    act = still(w)
    act.eo_rate[:] = 1.0
    for _ in range(3):  # 3 * pi > 5 pi / 3
        w.step(act)
    assert w.allies.eo_rad[0] == pytest.approx(300 / 180 * math.pi)
    act.eo_rate[:] = -0.5
    w.step(act)
    assert w.allies.eo_rad[0] == pytest.approx(300 / 180 * math.pi - math.pi / 2)


def test_radar_switch(make_world):
    w = make_world([(1000.0, 1000.0)], [FAR])
    act = still(w)
    act.radar_on[:] = False
    w.step(act)
    assert not w.allies.radar_on[0]
    dr = [i for i, s in enumerate(w.sensors.ids) if s == "dr-1"][0]
    assert not w.detections.sensor_active[dr]


@pytest.mark.parametrize(
    "effector, controlled, expected",
    [
        ("emp", False, True),
        ("spoof", False, True),
        ("jam", False, False),
        ("hack", False, False),
        ("jam", True, True),
        ("hack", True, True),
        (None, True, False),
    ],
)
def test_neutralization_rule(make_world, effector, controlled, expected):
    # u = EMP or GPSS or (g * EJ) or (g * EH), within r_N = 10 m
    w = make_world([(1000.0, 1000.0)], [(1006.0, 1008.0)], controlled=[controlled], params={"pr_empd": 0.0})
    act = still(w)
    if effector:
        getattr(act, effector)[:] = True
    res = w.step(act)
    assert bool(not w.enemies.functional[0]) is expected
    assert (res.neutralized.tolist() == [0]) is expected


def test_neutralization_needs_range(make_world):
    w = make_world([(1000.0, 1000.0)], [(1006.0, 1008.1)])  # 10.06 m
    act = still(w)
    act.spoof[:] = True
    w.step(act)
    assert w.enemies.functional[0]


def test_spoof_immune_enemy_needs_another_effector(make_world):
    w = make_world([(1000.0, 1000.0)], [(1005.0, 1000.0)])
    w.enemies.spoof_immune[:] = True
    act = still(w)
    act.spoof[:] = True
    w.step(act)
    assert w.enemies.functional[0]


def test_emp_auto_destruction_rate():
    # one Bernoulli draw per firing: P(destroyed) = pr_EMPD = 0.25
    from tests.sim_vehicles.conftest import build_world

    g = np.arange(-30, 30) * 50.0  # a 60 x 60 grid of allies, all within the GCS's range
    xy = np.stack(np.meshgrid(g, g), axis=-1).reshape(-1, 2) + np.asarray(RA)
    n = len(xy)
    w = build_world(xy, [FAR])
    act = still(w)
    act.emp[:] = True
    res = w.step(act)
    rate = res.emp_destroyed.size / n
    assert abs(rate - 0.25) < 4 * math.sqrt(0.25 * 0.75 / n)
    assert w.allies.emp_used.all()
    assert (~w.allies.functional).sum() == res.emp_destroyed.size
    # a destroyed ally no longer moves
    dead = res.emp_destroyed[0]
    before = w.allies.pos_m[dead].copy()
    act = still(w)
    act.speed_ratio[:] = 1.0
    w.step(act)
    np.testing.assert_array_equal(w.allies.pos_m[dead], before)


def test_gcs_controlled_enemy_dies_out_of_range(make_world):
    # enemy at 2999 m from its GCS, flying away from it at 5 m/s: dies at the tick it is beyond r_EGCS
    gcs = (0.0, 0.0)
    w = make_world([(5000.0, 5000.0)], [(2999.0, 0.0)], controlled=[True], gcs_pos=[gcs], speed=5.0)
    act = still(w)
    away = np.array([[5.0, 0.0]])
    res = w.step(act, enemy_vel_m_s=away)  # at x_t: 2999 <= 3000 -> alive; moves to 3004
    assert w.enemies.functional[0] and res.lost_link.size == 0
    res = w.step(act, enemy_vel_m_s=away)  # at x_t: 3004 > 3000 -> dies
    assert not w.enemies.functional[0] and res.lost_link.tolist() == [0]
    assert res.outcome == "success"


def test_pre_programmed_enemy_ignores_gcs_range(make_world):
    w = make_world([(5000.0, 5000.0)], [(2999.0, 0.0)], controlled=[False], speed=5.0)
    act = still(w)
    for _ in range(3):
        w.step(act, enemy_vel_m_s=np.array([[5.0, 0.0]]))
    assert w.enemies.functional[0]


def test_defeat_when_an_enemy_enters_the_area(make_world):
    w = make_world([(1000.0, 1000.0)], [(3000.0, 3105.0)], speed=6.0)
    res = w.step(still(w))  # 105 -> 99 m from the centre, r_RA = 100
    assert res.terminated and res.outcome == "defeat" and not w.alive


def test_success_when_every_enemy_is_neutralized(make_world):
    w = make_world([(1000.0, 1000.0), (2000.0, 1000.0)], [(1003.0, 1000.0), (2000.0, 1004.0)])
    act = still(w)
    act.spoof[:] = True
    res = w.step(act)
    assert res.terminated and res.outcome == "success"


def test_timeout_after_timelimit(make_world):
    w = make_world([(1000.0, 1000.0)], [FAR], params={"timeout_ticks": 5})
    act = still(w)
    outcomes = [w.step(act).outcome for _ in range(5)]
    assert outcomes == [None, None, None, None, "timeout"]  # t = 6 > 5
    assert not w.alive


def test_absorbing_state(make_world):
    w = make_world([(1000.0, 1000.0)], [(3000.0, 3105.0)], speed=6.0)
    w.step(still(w))
    pos = w.enemies.pos_m.copy()
    act = still(w)
    act.speed_ratio[:] = 1.0
    res = w.step(act)
    assert res.reward == 0.0 and res.terminated and res.outcome == "defeat"
    np.testing.assert_array_equal(w.enemies.pos_m, pos)


def test_reward_terms(make_world):
    # r_tracking = - sum_ij f_i f_j l_j tanh(||dp_ij||_1) - sum_i f_i tanh(|u_MA| + |u_SR|)
    # r_neutralization = sum_ij f_i u_i f_j l_j 1(||dp_ij||_2 <= r_N)
    w = make_world([(1000.0, 1000.0)], [(1000.3, 1000.4), FAR], payload=[2, 1], params={"pr_empd": 0.0})
    act = still(w)
    act.speed_ratio[:] = 0.2
    act.move_angle_rad[:] = -0.5
    act.spoof[:] = True
    res = w.step(act)
    d1_near = 0.3 + 0.4
    d1_far = 2000.0 + 4500.0
    expected = -(2 * math.tanh(d1_near) + 1 * math.tanh(d1_far)) - math.tanh(0.5 + 0.2) + 2 * 1
    assert res.reward == pytest.approx(expected, abs=1e-12)
    assert res.ally_rewards.sum() == pytest.approx(res.reward)


def test_tanh_scale_parameter(make_world):
    w = make_world([(1000.0, 1000.0)], [(1100.0, 1000.0)], payload=[1], params={"tanh_scale_m": 100.0})
    res = w.step(still(w))
    assert res.reward == pytest.approx(-math.tanh(1.0) - math.tanh(0.0))


def test_ally_out_of_gcs_range_returns(make_world):
    w = make_world([(3000.0 + 3001.0, 3000.0)], [FAR])
    assert not w.allies.gcs_controlled[0]
    act = still(w)
    act.speed_ratio[:] = 1.0
    act.move_angle_rad[:] = 0.0  # away from the GCS: ignored
    w.step(act)
    assert w.allies.pos_m[0, 0] == pytest.approx(6001.0 - 10.0)
    assert w.allies.gcs_controlled[0]


@pytest.mark.parametrize("name", ["default", "decoy", "overloaded", "contested", "decoy-family"])
def test_same_seed_same_trial_bit_for_bit(name):
    from sim_vehicles.baselines import PursuitPolicy

    def trial(seed):
        w = World(load_scenario(name), seed=seed)
        pol = PursuitPolicy()
        states = []
        for _ in range(60 if name == "overloaded" else 400):
            if not w.alive:
                break
            w.step(pol(w))
            states.append((w.allies.pos_m.copy(), w.enemies.pos_m.copy(), w.detections.det_pos_m.copy()))
        return states, w.outcome

    a, oa = trial(11)
    b, ob = trial(11)
    c, _ = trial(12)
    assert oa == ob and len(a) == len(b)
    for x, y in zip(a, b):
        for u, v in zip(x, y):
            assert np.array_equal(u, v)
    assert not np.array_equal(a[0][1], c[0][1])


def test_enemies_fly_to_the_area():
    w = World(load_scenario("default"), seed=3)
    before = np.linalg.norm(w.enemies.pos_m - np.asarray(RA), axis=1)
    w.step(still(w))
    after = np.linalg.norm(w.enemies.pos_m - np.asarray(RA), axis=1)
    np.testing.assert_allclose(before - after, w.enemies.speed_m_s, rtol=1e-9)


def test_staggered_launch():
    import dataclasses

    sc = load_scenario("default")
    sc = dataclasses.replace(sc, enemies=dataclasses.replace(sc.enemies, plan="staggered", stagger_ticks=(5, 5)))
    w = World(sc, seed=0)
    p0 = w.enemies.pos_m.copy()
    for _ in range(4):
        w.step(still(w))
    np.testing.assert_array_equal(w.enemies.pos_m, p0)
    w.step(still(w))
    w.step(still(w))
    assert (w.enemies.pos_m != p0).any()


def test_decoys_loiter_then_flee():
    w = World(load_scenario("decoy"), seed=0)
    decoy = np.flatnonzero(w.enemies.role == 1)
    assert decoy.size == 2 and w.enemies.gcs_controlled[decoy].all()
    ra = np.asarray(RA)
    for _ in range(40):
        w.step(still(w))  # allies hover near the area, at more than 250 m from the decoys
    d = np.linalg.norm(w.enemies.pos_m[decoy] - ra, axis=1)
    np.testing.assert_allclose(d, 350.0, atol=1e-6)
    # an ally comes within 250 m: the decoy flees straight away from it at 9 m/s
    a = w.allies
    a.pos_m[0] = w.enemies.pos_m[decoy[0]] + np.array([100.0, 0.0])
    before = w.enemies.pos_m[decoy[0]].copy()
    w.step(still(w))
    np.testing.assert_allclose(w.enemies.pos_m[decoy[0]] - before, [-9.0, 0.0], atol=1e-9)


def test_manoeuvring_threats_weave_about_their_course():
    """``weave_rad``: each threat's heading swings about the bearing to the area within the
    amplitude, at its own phase, at its own speed; 0 (every shipped scenario but the study's
    ``manoeuvre`` test configuration) flies straight."""
    import dataclasses

    from sim_vehicles.scenario import load_scenario

    sc = load_scenario("contested")
    sc = dataclasses.replace(
        sc, enemies=dataclasses.replace(sc.enemies, count=(5, 5), weave_rad=0.6, weave_period_s=40.0)
    )
    w = World(sc, seed=3)
    p_ra = np.asarray(sc.params.p_ra_m)
    offsets = []
    for k in range(0, 80, 4):
        w.tick = k
        cmd = w.attacker_command()
        to_ra = p_ra - w.enemies.pos_m
        ang = np.arctan2(cmd[:, 1], cmd[:, 0]) - np.arctan2(to_ra[:, 1], to_ra[:, 0])
        offsets.append(np.angle(np.exp(1j * ang)))
        assert np.allclose(np.hypot(cmd[:, 0], cmd[:, 1]), w.enemies.speed_m_s)  # the speed is kept
    off = np.array(offsets)
    assert np.abs(off).max() <= 0.6 + 1e-9 and np.abs(off).max() > 0.55  # within, and up to, the amplitude
    assert len({round(float(x), 6) for x in off[0]}) == 5  # every enemy at its own phase
    straight = World(load_scenario("contested"), seed=3)
    to_ra = p_ra - straight.enemies.pos_m
    cmd = straight.attacker_command()
    assert np.allclose(cmd / np.hypot(cmd[:, :1], cmd[:, 1:]), to_ra / np.hypot(to_ra[:, :1], to_ra[:, 1:]))


def test_decoy_family_draws_a_new_attack_every_trial_within_its_intervals():
    """``plan: decoy-family``: each trial's seed draws the counts, the decoys' side, spread and
    loiter radius, the threats' bearings (around the opposite side), distances, speeds, launch
    delays and payloads from ``DecoyFamily``'s intervals; the decoys loiter at that trial's radius."""
    from sim_vehicles.attacker import ROLE_DECOY
    from sim_vehicles.scenario import load_scenario

    sc = load_scenario("decoy-family")
    f, p_ra = sc.enemies.family, np.asarray(sc.params.p_ra_m)
    counts, radii = set(), set()
    for seed in range(40):
        e = World(sc, seed=seed).enemies
        decoy = e.role == ROLE_DECOY
        n_d, n_t = int(decoy.sum()), int((~decoy).sum())
        assert f.decoys[0] <= n_d <= f.decoys[1] and f.threats[0] <= n_t <= f.threats[1]
        assert decoy[:n_d].all()  # decoys first
        rel = e.pos_m - p_ra
        dist, bearing = np.hypot(rel[:, 0], rel[:, 1]), np.arctan2(rel[:, 1], rel[:, 0])
        assert f.standoff_m[0] <= e.standoff_m <= f.standoff_m[1]
        assert f.evade_range_m[0] <= e.evade_range_m <= f.evade_range_m[1]
        gap = dist[decoy] - e.standoff_m
        assert np.all((gap >= f.decoy_gap_m[0] - 1e-6) & (gap <= f.decoy_gap_m[1] + 1e-6))
        assert np.all((dist[~decoy] >= f.threat_distance_m[0]) & (dist[~decoy] <= f.threat_distance_m[1]))
        side = np.angle(np.exp(1j * bearing[decoy]).mean())  # within half the spread of the drawn side
        off = np.angle(np.exp(1j * (bearing[~decoy] - side - np.pi)))
        assert np.all(np.abs(off) <= max(map(abs, f.threat_offset_rad)) + f.decoy_spread_rad[1] / 2 + 1e-9)
        assert np.all(e.payload[~decoy] >= f.threat_payload[0]) and np.all(e.payload[decoy] <= f.decoy_payload[1])
        assert np.all(e.launch_tick[decoy] == 0)
        assert np.all(e.launch_tick[~decoy] <= f.threat_delay_s[1] / sc.params.dt_s)
        assert e.gcs_controlled[decoy].all() or not np.isfinite(e.gcs_pos_m[decoy]).all()
        counts.add((n_d, n_t))
        radii.add(round(e.standoff_m))
    assert len(counts) == 6 and len(radii) > 30  # every combination of counts, a radius per trial
    w = World(sc, seed=5)
    w.allies.functional[:] = False  # nobody to flee from
    for _ in range(200):
        w.enemies.pos_m += w.attacker_command() * sc.params.dt_s
        w.tick += 1
    decoy = w.enemies.role == ROLE_DECOY
    d = np.hypot(*(w.enemies.pos_m[decoy] - p_ra).T)
    assert np.allclose(d, w.enemies.standoff_m, atol=1.0)  # loitering at the trial's own radius
