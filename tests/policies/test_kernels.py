"""The compiled tactics (``policies.kernels``) against the array code they replaced, bit for bit.

``intercept_time_arrays`` and ``threat_arrays`` are the numpy formulation the kernels were written
from (kept here as the reference): random scenes, degenerate geometry (a target as fast as the
drone, zero distance, standing targets), ties, more drones than tracks and the reverse, and
current assignments (hysteresis). Equality is exact: the kernels do the same arithmetic in the
same order.
"""

import dataclasses
import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linear_sum_assignment

from policies import kernels
from policies.tactics import ThreatParams, intercept_time, threat, threat_value
from policies.tracks import TrackArrays


def intercept_time_arrays(rel_m, target_vel_m_s, speed_m_s):
    v = np.broadcast_to(target_vel_m_s, rel_m.shape)
    a = (v * v).sum(-1) - speed_m_s * speed_m_s
    b = 2.0 * (rel_m * v).sum(-1)
    c = (rel_m * rel_m).sum(-1)
    disc = b * b - 4.0 * a * c
    ok = disc >= 0.0
    sq = np.sqrt(np.where(ok, disc, 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        quad = np.abs(a) > 1e-9
        r1 = (-b - sq) / (2.0 * a)
        r2 = (-b + sq) / (2.0 * a)
        lin = np.where(b < 0.0, -c / b, np.inf)
    r1 = np.where(ok & quad & (r1 >= 0.0), r1, np.inf)
    r2 = np.where(ok & quad & (r2 >= 0.0), r2, np.inf)
    out = np.where(quad, np.minimum(r1, r2), np.where(np.abs(b) > 0, lin, np.where(c == 0, 0.0, np.inf)))
    out = np.where(c <= 1e-12, 0.0, out)
    return np.where(np.isfinite(out) & (out >= 0.0), out, np.inf)


def threat_arrays(ally_pos_m, ally_ok, tracks, *, speed_m_s, p_ra_m, r_ra_m, current_rows=None, prm=ThreatParams()):
    n = ally_pos_m.shape[0]
    out = np.full(n, -1, dtype=np.int64)
    k = len(tracks)
    free = np.flatnonzero(ally_ok)
    if k == 0 or free.size == 0:
        return out
    value, tta = threat_value(tracks, p_ra_m, r_ra_m, prm)
    rel = tracks.pos_m[None, :, :] - ally_pos_m[:, None, :]
    tau = intercept_time_arrays(rel, tracks.vel_m_s[None, :, :], speed_m_s)
    tau = np.minimum(tau, 1e5)
    cost = tau + prm.late_penalty_s * (tau >= tta[None, :]) - prm.threat_weight_s * value[None, :]
    if current_rows is not None:
        cur = np.asarray(current_rows)
        keep = (cur >= 0) & (cur < k)
        rows_k, cols_k = np.flatnonzero(keep), cur[keep]
        cost[rows_k, cols_k] -= prm.hysteresis_s + prm.hysteresis_frac * prm.threat_weight_s * value[cols_k]
    while free.size:
        rows, cols = linear_sum_assignment(cost[free])
        out[free[rows]] = cols
        free = np.delete(free, rows)
    return out


def _same(a, b):
    return np.array_equal(np.asarray(a), np.asarray(b), equal_nan=True)


def test_intercept_time_degenerate_cases_as_the_array_code():
    speed = 10.0
    rel = np.array([[0.0, 0.0], [1e-7, 0.0], [100.0, 0.0], [100.0, 0.0], [100.0, 0.0], [-50.0, 30.0], [0.0, 0.0]])
    vel = np.array([[3.0, 0.0], [0.0, 0.0], [10.0, 0.0], [-10.0, 0.0], [0.0, 10.0], [12.0, -1.0], [10.0, 0.0]])
    assert _same(intercept_time(rel, vel, speed), intercept_time_arrays(rel, vel, speed))
    # broadcasting of the velocity over a (N, K, 2) grid, as the threat assignment uses it
    grid = np.random.default_rng(1).normal(size=(4, 3, 2)) * 500
    tv = np.random.default_rng(2).normal(size=(1, 3, 2)) * 8
    assert _same(intercept_time(grid, tv, speed), intercept_time_arrays(grid, tv, speed))


@settings(max_examples=300, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), m=st.integers(0, 40), speed=st.sampled_from([0.0, 3.0, 10.0, 12.5]),
       snap=st.booleans())
def test_intercept_time_random_rows_as_the_array_code(seed, m, speed, snap):
    rng = np.random.default_rng(seed)
    rel = rng.normal(size=(m, 2)) * rng.choice([1e-7, 1.0, 100.0, 3000.0], size=(m, 1))
    vel = rng.normal(size=(m, 2)) * rng.choice([0.0, 3.0, 10.0, 20.0], size=(m, 1))
    if snap and m:  # targets exactly as fast as the drone: the linear case
        vel = vel / np.maximum(np.linalg.norm(vel, axis=1, keepdims=True), 1e-12) * speed
    assert _same(intercept_time(rel, vel, speed), intercept_time_arrays(rel, vel, speed))


def _tracks(rng, k, integer_grid):
    pos = rng.normal(size=(k, 2)) * 1500
    vel = rng.normal(size=(k, 2)) * 4
    if integer_grid:  # coarse positions: ties in the cost matrix
        pos, vel = np.round(pos / 500) * 500, np.round(vel)
    return TrackArrays(ids=np.arange(k) + 10, pos_m=pos, vel_m_s=vel, payload=rng.integers(-1, 4, size=k),
                       gcs_controlled=np.zeros(k, dtype=bool), pos_std_m=np.ones(k))


@settings(max_examples=300, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(0, 9), k=st.integers(0, 9), ties=st.booleans(),
       current=st.booleans())
def test_threat_assignment_as_the_array_code(seed, n, k, ties, current):
    rng = np.random.default_rng(seed)
    tracks = _tracks(rng, k, ties)
    ally = rng.normal(size=(n, 2)) * 300
    if ties:
        ally = np.round(ally / 300) * 300
    ok = rng.random(n) < 0.8
    cur = rng.integers(-1, k + 2, size=n) if current else None  # rows past the end are ignored
    kw = dict(speed_m_s=10.0, p_ra_m=(0.0, 0.0), r_ra_m=100.0, current_rows=cur)
    want = threat_arrays(ally, ok, tracks, **kw)
    assert np.array_equal(threat(ally, ok, tracks, **kw), want)
    if current:  # the current targets by track id (ids that are not tracks': none), as Tactic keeps them
        ids = np.where((cur >= 0) & (cur < k), tracks.ids[np.clip(cur, 0, max(k - 1, 0))] if k else -1, 10_000 + cur)
        by_id = dict(kw, current_rows=None, current_ids=ids)
        assert np.array_equal(threat(ally, ok, tracks, **by_id), want)
        rows = np.where(cur < k, cur, -1).astype(np.int64)  # rows as the tactics give them, and their ids
        assert np.array_equal(kernels.row_ids(rows, tracks.ids.astype(np.int64)),
                              np.where(rows >= 0, tracks.ids[np.maximum(rows, 0)] if k else -1, -1))


def test_threat_ignores_positions_of_drones_that_are_not_ok_but_refuses_bad_tracks():
    rng = np.random.default_rng(3)
    tracks = _tracks(rng, 3, False)
    ally = rng.normal(size=(4, 2)) * 300
    ok = np.array([True, False, True, True])
    ally[1] = np.nan  # a drone with no telemetry yet
    kw = dict(speed_m_s=10.0, p_ra_m=(0.0, 0.0), r_ra_m=100.0)
    assert np.array_equal(threat(ally, ok, tracks, **kw), threat_arrays(ally, ok, tracks, **kw))
    bad = TrackArrays(ids=tracks.ids, pos_m=np.where(np.arange(3)[:, None] == 1, np.nan, tracks.pos_m),
                      vel_m_s=tracks.vel_m_s, payload=tracks.payload, gcs_controlled=tracks.gcs_controlled)
    fast = dataclasses.replace(tracks, vel_m_s=np.where(np.arange(3)[:, None] == 2, np.inf, tracks.vel_m_s))
    lost = ally.copy()
    lost[3, 1] = -np.inf  # a drone that is ok with a position that is not
    for a, t in ((ally, bad), (ally, fast), (lost, tracks)):
        try:
            threat(a, ok, t, **kw)
        except ValueError as exc:
            assert "not finite" in str(exc)
        else:
            raise AssertionError("a position or velocity that is not finite was accepted")


def index_of_arrays(track_ids, ids):
    """``TrackArrays.index_of`` as array code (the reference of ``kernels.index_rows``)."""
    ids = np.asarray(ids, dtype=np.int64)
    out = np.full(ids.shape, -1, dtype=np.int64)
    if len(track_ids) == 0 or ids.size == 0:
        return out
    order = np.argsort(track_ids, kind="stable")
    sorted_ids = track_ids[order]
    pos = np.clip(np.searchsorted(sorted_ids, ids), 0, len(track_ids) - 1)
    hit = sorted_ids[pos] == ids
    out[hit] = order[pos[hit]]
    return out


@settings(max_examples=300, deadline=None)
@given(st.lists(st.integers(-3, 12), max_size=12), st.lists(st.integers(-5, 16), max_size=8))
def test_index_of_as_the_array_code(track_ids, ids):
    """Rows of ids, absent ones, repeated track ids (the first row) and empty sides."""
    k = len(track_ids)
    tracks = TrackArrays(ids=np.array(track_ids, dtype=np.int64), pos_m=np.zeros((k, 2)), vel_m_s=np.zeros((k, 2)),
                         payload=np.zeros(k, dtype=np.int64), gcs_controlled=np.zeros(k, dtype=bool))
    got = tracks.index_of(np.array(ids, dtype=np.int64))
    want = index_of_arrays(tracks.ids, np.array(ids, dtype=np.int64))
    assert got.dtype == want.dtype and got.shape == want.shape and np.array_equal(got, want)
    assert tracks.index_of(np.zeros((0,), dtype=np.int64)).shape == (0,)


def rules_arrays(state, prm, v_as, v_eo, eo_max, dt, heading_rad, eo_rad, ally_pos_m, ally_ok, emp_allowed, target_row, tracks):
    """``DroneRules.apply`` as array code (the reference of ``kernels.rules_fire`` and
    ``rules_point``); ``state`` = [engaged, engaged_id], replaced as the rules replace theirs."""
    from sim_vehicles.geometry import wrap_angle as wrap

    n = heading_rad.shape[0]
    engaged, engaged_id = state
    has = (target_row >= 0) & ally_ok
    rows = np.maximum(target_row, 0)
    rel = np.zeros((n, 2))
    if len(tracks):
        rel[has] = tracks.pos_m[rows[has]] - ally_pos_m[has]
    d = np.linalg.norm(rel, axis=1)
    margin = np.zeros(n)
    if len(tracks):
        margin[has] = np.minimum(prm.fire_sigmas * tracks.std()[rows[has]], prm.fire_margin_max_m)
    in_range = has & (d <= prm.fire_range_m + margin)
    sure = has & (d <= prm.fire_range_m)
    tid = np.where(has, tracks.ids[rows] if len(tracks) else -1, -1)
    same = tid == engaged_id
    engaged = np.where(in_range, np.where(same, engaged + 1, 1), 0)
    engaged_id = np.where(in_range, tid, -1)
    state[:] = [engaged, engaged_id]
    rf = np.zeros(n, dtype=bool)
    if len(tracks):
        rf[has] = tracks.gcs_controlled[rows[has]]
    esc = engaged > prm.escalate_ticks
    link = in_range & (rf | esc)
    spoof = in_range & (~rf | esc)
    emp = sure & (engaged > prm.emp_ticks) & emp_allowed
    bearing = np.arctan2(rel[:, 1], rel[:, 0])
    turn = wrap(bearing - heading_rad) / max(v_as * dt, 1e-9)
    heading_rate = np.where(has, np.clip(turn, -1.0, 1.0), 1.0)
    new_heading = heading_rad + v_as * dt * heading_rate
    eo_want = np.where(has, np.clip(wrap(bearing - new_heading), -eo_max, eo_max), 0.0)
    eo_rate = np.clip((eo_want - eo_rad) / max(v_eo * dt, 1e-9), -1.0, 1.0)
    return emp, link, spoof, heading_rate, eo_rate


@settings(max_examples=150, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 7), st.integers(0, 6), st.booleans(), st.booleans())
def test_drone_rules_as_the_array_code(seed, n, k, exact, snap):
    """Effectors and pointing over ticks of engagement (the counters carried), drones within and
    beyond r_N and its margin, exact tracks and uncertain ones, targets on a drone's heading,
    drones not ok, rows without tracks."""
    from policies.drone import DroneRules, RuleParams

    rng = np.random.default_rng(seed)
    prm = RuleParams(fire_range_m=10.0, escalate_ticks=2, emp_ticks=4)
    v_as, v_eo, eo_max, dt = 0.4, math.pi / 2, 1.2, 1.0
    rules = DroneRules(prm, v_as, v_eo, eo_max, dt)
    state = [np.zeros(n, dtype=np.int64), np.full(n, -1, dtype=np.int64)]
    track_ids = rng.permutation(40)[:k].astype(np.int64)
    for _ in range(12):
        pos = rng.normal(size=(k, 2)) * 15
        std = None if exact else np.abs(rng.normal(size=k)) * 4
        tracks = TrackArrays(ids=track_ids, pos_m=pos, vel_m_s=np.zeros((k, 2)), payload=np.zeros(k, dtype=np.int64),
                             gcs_controlled=rng.random(k) < 0.5, pos_std_m=std)
        ally = rng.normal(size=(n, 2)) * 15
        rows = rng.integers(-1, k, n) if k else rng.integers(-1, 2, n)  # rows >= 0 without tracks too
        heading = rng.uniform(-4, 4, n)
        eo = rng.uniform(-1.5, 1.5, n)
        ok, emp_ok = rng.random(n) < 0.85, rng.random(n) < 0.7
        if snap and k:  # targets straight ahead (a zero turn); drone 0 held at r_N of track 0 (the EMP's bound)
            rows[0], ok[0], emp_ok[0] = 0, True, True
            ally[0] = pos[0] - (10.0, 0.0)
            r = np.maximum(rows, 0)
            heading = np.where(rows >= 0, np.arctan2(pos[r, 1] - ally[:, 1], pos[r, 0] - ally[:, 0]), heading)
        fx = rules.apply(heading, eo, ally, ok, emp_ok, rows.astype(np.int64), tracks)
        want = rules_arrays(state, prm, v_as, v_eo, eo_max, dt, heading, eo, ally, ok, emp_ok, rows, tracks)
        got = (fx.emp, fx.jam, fx.spoof, fx.heading_rate, fx.eo_rate)
        for g, w in zip(got, want):
            assert g.dtype == w.dtype and g.shape == w.shape
            assert np.array_equal(g, w) and np.array_equal(np.signbit(g), np.signbit(w))
        assert np.array_equal(fx.hack, fx.jam) and fx.hack is not fx.jam
        assert np.array_equal(rules.engaged, state[0]) and np.array_equal(rules.engaged_id, state[1])


def _numpy_is_libm() -> bool:
    """Whether numpy's arctan2 gives libm's bits here (no SIMD version of it: x86-64 up to AVX2)."""
    y, x = np.random.default_rng(0).normal(size=(2, 4000)) * 100
    return np.array_equal(np.arctan2(y, x), [math.atan2(a, b) for a, b in zip(y, x)])


def heuristic_arrays(rel, vel, v_max, dt):
    """``experts.Heuristic.act`` as array code (the reference of ``kernels.lead_command``)."""
    tau = intercept_time_arrays(rel, vel, v_max)
    lead = np.where(np.isfinite(tau), np.maximum(tau, dt), dt)
    aim = rel + vel * lead[:, None]
    speed = np.clip(np.linalg.norm(aim, axis=1) / (v_max * dt), 0.0, 1.0)
    return np.stack((speed, np.arctan2(aim[:, 1], aim[:, 0])), axis=1)


def station_arrays(ally_pos, station, radius, v_max, dt):
    """``drone.station_motion`` as array code (the reference of ``kernels.station_rows``)."""
    to = np.asarray(station, dtype=float)[None, :] - ally_pos
    d = np.linalg.norm(to, axis=1)
    speed = np.where(d > radius, np.clip((d - radius * 0.5) / (v_max * dt), 0.0, 1.0), 0.0)
    return np.stack((speed, np.arctan2(to[:, 1], to[:, 0])), axis=1)


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(0, 9), st.sampled_from([0.0, 0.5, 1.0, 3.0]), st.booleans())
def test_heuristic_and_station_motion_as_the_array_code(seed, m, speed_of_targets, snap):
    """Targets slower and faster than the drone (no intercept: one tick's lead), as fast, standing,
    at the drone itself and within a tick; drones inside, at and beyond the station radius."""
    from policies.drone import station_motion
    from policies.experts import Heuristic

    rng = np.random.default_rng(seed)
    v_max, dt, radius = 10.0, 1.0, 300.0
    rel = rng.normal(size=(m, 2)) * 10 ** rng.uniform(-1, 3, size=(m, 1))
    vel = rng.normal(size=(m, 2))
    vel = vel / np.maximum(np.linalg.norm(vel, axis=1, keepdims=True), 1e-9) * speed_of_targets * v_max
    if snap and m:
        rel[0] = 0.0
        vel[-1] = 0.0
    got = Heuristic(v_max, dt).act(rel, vel)
    want = heuristic_arrays(rel, vel, v_max, dt)
    assert got.shape == want.shape == (m, 2)
    if _numpy_is_libm():  # the kernel's atan2 is libm's: numpy's bits up to AVX2
        assert np.array_equal(got, want) and np.array_equal(np.signbit(got), np.signbit(want))
    else:  # numpy's AVX-512 arctan2 may differ in the last bits
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-15)
    station = rng.normal(size=2) * 100
    pos = station + rng.normal(size=(m, 2)) * rng.choice([10.0, 300.0, 3000.0])
    if snap and m:
        pos[0] = station + (radius, 0.0)  # at the radius: inside
        pos[-1] = station
    got = station_motion(pos, tuple(station), radius, v_max, dt)
    want = station_arrays(pos, station, radius, v_max, dt)
    assert got.shape == want.shape and np.array_equal(got, want) and np.array_equal(np.signbit(got), np.signbit(want))


def transitions_arrays(has_target, functional, target_id, fired, rel_t, tracks_next, ally_pos, killed_ids, rose,
                       reward, kill_bonus, v_step, ally_rewards):
    """``samples.transitions`` as array code, up to the observation (the kernel's reference)."""
    i = np.flatnonzero(has_target & functional)
    tid = target_id[i]
    row = tracks_next.index_of(tid)
    assessed = np.isin(tid, killed_ids) if len(killed_ids) else np.zeros(tid.shape, dtype=bool)
    killed = assessed | ((row < 0) & fired[i] & rose)
    keep = (row >= 0) | killed
    i, row, killed = i[keep], row[keep], killed[keep]
    rel2 = np.zeros((i.size, 2))
    vel2 = np.zeros((i.size, 2))
    alive = row >= 0
    rel2[alive] = tracks_next.pos_m[row[alive]] - ally_pos[i[alive]]
    vel2[alive] = tracks_next.vel_m_s[row[alive]]
    if reward == "shaped":
        d1 = np.linalg.norm(rel_t[i], axis=1)
        d2 = np.where(alive, np.linalg.norm(rel2, axis=1), 0.0)
        rew = np.where(killed, kill_bonus, (d1 - d2) / v_step)
    else:
        rew = np.asarray(ally_rewards, dtype=float)[i]
    return i, killed, rel2, vel2, rew


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(0, 8), st.integers(0, 6), st.booleans(), st.booleans(),
       st.sampled_from(["shaped", "paper"]), st.booleans())
def test_transitions_as_the_array_code(seed, n, k, rose, snap, reward, repeated_ids):
    """Drones with and without targets, targets gone or kept, kills assessed or inferred from a
    fire while the neutralization count rose, repeated track ids, zero distances."""
    from policies.kernels import transition_rows

    rng = np.random.default_rng(seed)
    pick = (lambda a: np.round(a)) if snap else (lambda a: a)
    ids = rng.choice(12, size=k, replace=repeated_ids).astype(np.int64)
    tracks = dataclasses.replace(_tracks(rng, k, snap), ids=ids)
    ally_pos = pick(rng.normal(0.0, 50.0, (n, 2)))
    if n and k:
        ally_pos[0] = tracks.pos_m[0]  # a drone on its target
    has_target, functional, fired = (rng.random(n) < 0.7), (rng.random(n) < 0.8), (rng.random(n) < 0.5)
    target_id = np.where(has_target, rng.integers(0, 14, n), -1).astype(np.int64)
    rel_t = pick(rng.normal(0.0, 30.0, (n, 2)))
    killed_ids = rng.choice(14, size=rng.integers(0, 3), replace=False).astype(np.int64)
    ally_rewards = rng.normal(size=n)
    want = transitions_arrays(has_target, functional, target_id, fired, rel_t, tracks, ally_pos, killed_ids, rose,
                              reward, 2.0, 10.0, ally_rewards)
    got = transition_rows(has_target, functional, target_id, fired, rel_t, ids, np.ascontiguousarray(tracks.pos_m, dtype=float).reshape(k, 2),
                          np.ascontiguousarray(tracks.vel_m_s, dtype=float).reshape(k, 2), ally_pos, killed_ids, rose,
                          reward == "shaped", 2.0, 10.0, ally_rewards if reward == "paper" else np.zeros(0))
    for a, b in zip(got, want):
        assert a.dtype == b.dtype and a.shape == b.shape
        assert _same(a, b)


def from_tracker_arrays(tracks) -> TrackArrays:
    """``tracks.from_tracker`` of a tracker snapshot as array code (before ``kernels.confirmed_tracks``)."""
    k = len(tracks.ids)
    cov = np.asarray(tracks.cov, dtype=float)
    out = TrackArrays(ids=np.asarray(tracks.ids, dtype=np.int64), pos_m=np.asarray(tracks.pos_m, dtype=float).reshape(k, 2),
                      vel_m_s=np.asarray(tracks.vel_m_s, dtype=float).reshape(k, 2),
                      payload=np.asarray(tracks.payload, dtype=np.int64).reshape(k),
                      gcs_controlled=np.asarray(tracks.gcs_controlled, dtype=bool).reshape(k),
                      pos_std_m=np.sqrt(np.maximum(cov[:, 0, 0] + cov[:, 1, 1], 0.0)) if k else np.zeros(0))
    return out.select(np.asarray(tracks.confirmed, dtype=bool).reshape(k))


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), k=st.integers(0, 12))
def test_tracks_from_a_snapshot_as_the_array_code(seed, k):
    """Confirmed rows, RMS errors (a negative, -0.0 or NaN variance sum included), dtypes."""
    import types

    from policies.tracks import from_tracker

    g = np.random.default_rng(seed)
    cov = g.normal(size=(k, 4, 4))
    for q in range(k):
        pick = g.integers(4)
        if pick == 0:
            cov[q, 0, 0] = cov[q, 1, 1] = -0.0
        elif pick == 1:
            cov[q, 1, 1] = np.nan
    snap = types.SimpleNamespace(ids=g.integers(0, 100, k), pos_m=g.normal(size=(k, 2)) * 1e3,
                                 vel_m_s=g.normal(size=(k, 2)), payload=g.integers(-1, 4, k),
                                 gcs_controlled=g.random(k) < 0.5, cov=cov, confirmed=g.random(k) < 0.7)
    got, ref = from_tracker(snap), from_tracker_arrays(snap)
    for name in ("ids", "pos_m", "vel_m_s", "payload", "gcs_controlled", "pos_std_m"):
        x, y = getattr(got, name), getattr(ref, name)
        assert x.dtype == y.dtype and x.shape == y.shape, name
        assert x.tobytes() == y.tobytes(), name  # bit for bit, the sign of a zero and NaN included


def observe_arrays(rel_m, target_vel_m_s=None):
    """``drone.observe`` as array code (before ``kernels.observe_rows``)."""
    rel = np.asarray(rel_m, dtype=float).reshape(-1, 2)
    x, y = rel[:, 0], rel[:, 1]
    d = np.sqrt(x * x + y * y)
    s = np.maximum(d, 1e-6)
    out = np.empty((rel.shape[0], 5 if target_vel_m_s is None else 7), dtype=np.float32)
    out[:, 0] = x / s
    out[:, 1] = y / s
    out[:, 2] = np.tanh(d / 10.0)
    out[:, 3] = np.tanh(d / 100.0)
    out[:, 4] = np.tanh(d / 1000.0)
    if target_vel_m_s is not None:
        out[:, 5:] = np.asarray(target_vel_m_s, dtype=float).reshape(-1, 2) / 10.0
    return out


@settings(max_examples=80, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), m=st.integers(0, 70), with_vel=st.booleans())
def test_observation_as_the_array_code(seed, m, with_vel):
    """Every length (numpy's tanh over three scales at once, its vector loop's tail included),
    distances from 0 to far beyond the tanh's saturation, -0.0, NaN and infinities."""
    from policies.drone import observe

    g = np.random.default_rng(seed)
    rel = g.normal(size=(m, 2)) * 10.0 ** g.uniform(-8, 5, size=(m, 1))
    if m:
        rel[g.random((m, 2)) < 0.05] = -0.0
        rel[g.random((m, 2)) < 0.03] = g.choice([np.nan, np.inf, -np.inf])
    vel = g.normal(size=(m, 2)) * 5.0 if with_vel else None
    with np.errstate(invalid="ignore"):
        got, ref = observe(rel, vel), observe_arrays(rel, vel)
    assert got.dtype == ref.dtype and got.shape == ref.shape
    assert got.tobytes() == ref.tobytes()


def target_rows_arrays(ok, rows, tracks, ally_pos_m):
    """``DecisionStack.act``'s targets as numpy code (the reference of ``kernels.target_rows``)."""
    n = ok.shape[0]
    has = ok & (rows >= 0)
    r = np.maximum(rows, 0)
    rel, vel = np.zeros((n, 2)), np.zeros((n, 2))
    if len(tracks):
        rel[has] = tracks.pos_m[r[has]] - ally_pos_m[has]
        vel[has] = tracks.vel_m_s[r[has]]
    target_id = np.where(has, tracks.ids[r] if len(tracks) else -1, -1)
    idx = np.flatnonzero(has)
    return has, rel, vel, target_id, idx, rel[idx], vel[idx]


@settings(max_examples=200, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(0, 12), k=st.integers(0, 6))
def test_target_rows_as_the_array_code(seed, n, k):
    """Drones not ok, drones without a row, no tracks at all (rows may still claim one, as an
    operator's order can), -0.0, NaN and infinite positions."""
    from policies import kernels

    g = np.random.default_rng(seed)
    tracks = TrackArrays(ids=g.permutation(50)[:k].astype(np.int64), pos_m=g.normal(size=(k, 2)) * 1e3,
                         vel_m_s=g.normal(size=(k, 2)) * 5, payload=np.zeros(k, dtype=np.int64),
                         gcs_controlled=np.zeros(k, dtype=bool))
    ally = g.normal(size=(n, 2)) * 1e3
    for a in (ally, tracks.pos_m, tracks.vel_m_s):
        if a.size:
            a[g.random(a.shape) < 0.05] = -0.0
            a[g.random(a.shape) < 0.03] = g.choice([np.nan, np.inf, -np.inf])
    ok = g.random(n) < 0.8
    rows = g.integers(-1, max(k, 1), n).astype(np.int64)
    got = kernels.target_rows(ok, rows, tracks.pos_m, tracks.vel_m_s, tracks.ids, ally)
    with np.errstate(invalid="ignore"):
        want = target_rows_arrays(ok, rows, tracks, ally)
    for a, b in zip(got, want):
        assert a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()
