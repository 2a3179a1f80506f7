"""Every compiled kernel of ``policies.kernels`` against its readable form (``Kernel.reference``),
bit for bit: random scenes, degenerate geometry (a target as fast as the drone, zero distance,
standing targets), ties, more drones than tracks and the reverse, NaN, -0.0 and infinities.
Exceptions, where the readable form's angle is numpy's and the kernel's libm's: they agree to the
last bits where numpy has a SIMD version of them (AVX-512), exactly elsewhere (checked here).

And the switch itself: a short training with ``CUAS_KERNELS=0`` (every readable form, torch's
update) against the compiled one.
"""

import copy
import dataclasses
import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linear_sum_assignment

import policies.buffers
import policies.drone
import policies.experts
import policies.samples
import policies.stack
import policies.supervision
import policies.tactics
import policies.tracks
from policies.buffers import Advice, Buffer, Rows, Samples, ring_add, ring_gather, route_samples
from policies.drone import (
    DroneRows,
    DroneRules,
    Engagement,
    RuleParams,
    StationKnobs,
    observe_rows,
    rules_fire,
    rules_point,
    station_rows,
)
from policies.experts import lead_command
from policies.samples import REWARD_KINDS, Decided, NextTick, RewardKnobs, transition_rows
from policies.stack import target_rows
from policies.tactics import ThreatParams, intercept_rows, intercept_time, row_ids, threat, threat_cost, threat_scene
from policies.tracks import TrackArrays, TrackerRows, confirmed_tracks, from_tracker, index_rows
from sim_vehicles.compiled import Kernel

READABLE_MODULES = (
    policies.tracks,
    policies.tactics,
    policies.experts,
    policies.drone,
    policies.supervision,
    policies.stack,
    policies.samples,
    policies.buffers,
)


def readable_forms(monkeypatch) -> None:
    """Every kernel of the policies by its readable form for the rest of the test: each name of a
    ``Kernel`` in the modules that call them (its own module's, or imported) is set to the
    kernel's reference, as ``CUAS_KERNELS=0`` would choose them in a fresh process."""
    for mod in READABLE_MODULES:
        for name, value in list(vars(mod).items()):
            if isinstance(value, Kernel):
                monkeypatch.setattr(mod, name, value.reference)


def both(k: Kernel, *args):
    """(compiled, readable) answers of kernel ``k`` to copies of ``args`` (either may write into them),
    and the two copies of the arguments after the calls."""
    got_args, want_args = copy.deepcopy(args), copy.deepcopy(args)
    with np.errstate(all="ignore"):
        return k.compiled()(*got_args), k.reference(*want_args), got_args, want_args


def same(got, want, where: str = "", close: bool = False) -> None:
    """Equal values of equal types, field by field; floats bit for bit (the signs of zeros too, NaN
    equal to NaN), or to 1e-12 with ``close``."""
    if isinstance(want, tuple):
        assert type(got) is type(want) and len(got) == len(want), where
        for i, (g, w) in enumerate(zip(got, want)):
            same(g, w, f"{where}.{getattr(want, '_fields', range(len(want)))[i]}", close)
        return
    if not isinstance(want, np.ndarray):
        ints = isinstance(got, (int, np.integer)) and isinstance(want, (int, np.integer))
        assert type(got) is type(want) or ints, (where, type(got), type(want))
        assert got == want or (got != got and want != want), where
        return
    assert isinstance(got, np.ndarray) and got.dtype == want.dtype and got.shape == want.shape, (
        where,
        getattr(got, "dtype", None),
        want.dtype,
        getattr(got, "shape", None),
        want.shape,
    )
    if want.dtype.names:  # a record array: its bytes
        assert got.tobytes() == want.tobytes(), where
    elif close and want.dtype.kind == "f":
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-15, err_msg=where)
    else:
        np.testing.assert_array_equal(got, want, err_msg=where)
        if want.dtype.kind == "f":
            np.testing.assert_array_equal(np.signbit(got), np.signbit(want), err_msg=where)


def _numpy_is_libm() -> bool:
    """Whether numpy's arctan2, cos and sin give libm's bits here (no SIMD versions: x86-64 up to AVX2)."""
    y, x = np.random.default_rng(0).normal(size=(2, 4000)) * 100
    return (
        np.array_equal(np.arctan2(y, x), [math.atan2(a, b) for a, b in zip(y, x)])
        and np.array_equal(np.cos(x), [math.cos(a) for a in x])
        and np.array_equal(np.sin(x), [math.sin(a) for a in x])
    )


NUMPY_IS_LIBM = _numpy_is_libm()


def _tracks(rng, k, integer_grid=False, ids=None) -> TrackArrays:
    pos = rng.normal(size=(k, 2)) * 1500
    vel = rng.normal(size=(k, 2)) * 4
    if integer_grid:  # coarse positions: ties in the cost matrix
        pos, vel = np.round(pos / 500) * 500, np.round(vel)
    return TrackArrays(
        ids=np.arange(k) + 10 if ids is None else ids,
        pos_m=pos,
        vel_m_s=vel,
        payload=rng.integers(-1, 4, size=k),
        gcs_controlled=rng.random(k) < 0.5,
        pos_std_m=np.abs(rng.normal(size=k)) * 3,
    )


def _spoil(rng, *arrays, nan=0.03, zero=0.05) -> None:
    """-0.0, NaN and infinities here and there."""
    for a in arrays:
        if a.size:
            a[rng.random(a.shape) < zero] = -0.0
            a[rng.random(a.shape) < nan] = rng.choice([np.nan, np.inf, -np.inf])


# -- tactics --------------------------------------------------------------------------------------


def test_intercept_rows_degenerate_cases():
    speed = 10.0
    rel = np.array([[0.0, 0.0], [1e-7, 0.0], [100.0, 0.0], [100.0, 0.0], [100.0, 0.0], [-50.0, 30.0], [0.0, 0.0]])
    vel = np.array([[3.0, 0.0], [0.0, 0.0], [10.0, 0.0], [-10.0, 0.0], [0.0, 10.0], [12.0, -1.0], [10.0, 0.0]])
    got, want, _, _ = both(intercept_rows, rel, vel, speed)
    same(got, want)
    assert want[[0, 1, 2, 3, 4, 6]].tolist() == [0.0, 0.0, np.inf, 5.0, np.inf, 0.0]  # at it, linear cases
    assert want[5] == pytest.approx((1260.0 - math.sqrt(1260.0**2 - 4 * 45.0 * 3400.0)) / 90.0)
    # broadcasting of the velocity over a (N, K, 2) grid, as the threat assignment uses it
    grid = np.random.default_rng(1).normal(size=(4, 3, 2)) * 500
    tv = np.random.default_rng(2).normal(size=(1, 3, 2)) * 8
    flat = intercept_rows.reference(grid.reshape(-1, 2), np.broadcast_to(tv, grid.shape).reshape(-1, 2), speed)
    same(intercept_time(grid, tv, speed), flat.reshape(4, 3))


@settings(max_examples=300, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    m=st.integers(0, 40),
    speed=st.sampled_from([0.0, 3.0, 10.0, 12.5]),
    snap=st.booleans(),
)
def test_intercept_rows_random_rows(seed, m, speed, snap):
    rng = np.random.default_rng(seed)
    rel = rng.normal(size=(m, 2)) * rng.choice([1e-7, 1.0, 100.0, 3000.0], size=(m, 1))
    vel = rng.normal(size=(m, 2)) * rng.choice([0.0, 3.0, 10.0, 20.0], size=(m, 1))
    if snap and m:  # targets exactly as fast as the drone: the linear case
        vel = vel / np.maximum(np.linalg.norm(vel, axis=1, keepdims=True), 1e-12) * speed
    got, want, _, _ = both(intercept_rows, rel, vel, speed)
    same(got, want)


def threat_arrays(ally_pos_m, ally_ok, tracks, *, speed_m_s, p_ra_m, r_ra_m, current_rows=None, prm=ThreatParams()):
    """``threat`` as the readable cost and scipy's rounds (the reference of the assignment's rounds)."""
    n = ally_pos_m.shape[0]
    out = np.full(n, -1, dtype=np.int64)
    free = np.flatnonzero(ally_ok)
    if len(tracks) == 0 or free.size == 0:
        return out
    cur = np.full(n, -1, dtype=np.int64) if current_rows is None else np.asarray(current_rows, dtype=np.int64)
    cost = threat_cost(ally_pos_m, tracks.rows, cur, prm.knobs(speed_m_s, p_ra_m, r_ra_m))
    while free.size:
        rows, cols = linear_sum_assignment(cost[free])
        out[free[rows]] = cols
        free = np.delete(free, rows)
    return out


@settings(max_examples=300, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(0, 9),
    k=st.integers(0, 9),
    ties=st.booleans(),
    current=st.booleans(),
    spoil=st.booleans(),
)
def test_threat_scene_and_assignment(seed, n, k, ties, current, spoil):
    """The scene (finiteness, free drones, cost matrix with its hysteresis, by row and by id),
    the current targets by id, and the assignment's rounds."""
    rng = np.random.default_rng(seed)
    tracks = _tracks(rng, k, ties)
    ally = rng.normal(size=(n, 2)) * 300
    if ties:
        ally = np.round(ally / 300) * 300
    ok = rng.random(n) < 0.8
    cur = rng.integers(-1, k + 2, size=n) if current else np.full(n, -1)  # rows past the end are ignored
    knobs = ThreatParams().knobs(10.0, (0.0, 0.0), 100.0)
    if spoil:
        _spoil(rng, ally, tracks.pos_m, tracks.vel_m_s, nan=0.01, zero=0.05)
    ids = np.where((cur >= 0) & (cur < k), tracks.ids[np.clip(cur, 0, max(k - 1, 0))] if k else -1, 10_000 + cur)
    for current_of, by_id in ((cur.astype(np.int64), False), (ids.astype(np.int64), True)):
        got, want, _, _ = both(threat_scene, ally, ok, tracks.rows, current_of, by_id, knobs)
        same(got, want)
    rows = np.where(cur < k, cur, -1).astype(np.int64)  # rows as the tactics give them, and their ids
    same(*both(row_ids, rows, tracks.rows.ids)[:2])
    if not want.finite:
        return
    kw = dict(speed_m_s=10.0, p_ra_m=(0.0, 0.0), r_ra_m=100.0, current_rows=cur)
    assert np.array_equal(threat(ally, ok, tracks, **kw), threat_arrays(ally, ok, tracks, **kw))


def test_threat_ignores_positions_of_drones_that_are_not_ok_but_refuses_bad_tracks():
    rng = np.random.default_rng(3)
    tracks = _tracks(rng, 3)
    ally = rng.normal(size=(4, 2)) * 300
    ok = np.array([True, False, True, True])
    ally[1] = np.nan  # a drone with no telemetry yet
    kw = dict(speed_m_s=10.0, p_ra_m=(0.0, 0.0), r_ra_m=100.0)
    assert np.array_equal(threat(ally, ok, tracks, **kw), threat_arrays(ally, ok, tracks, **kw))
    bad = TrackArrays(
        ids=tracks.ids,
        pos_m=np.where(np.arange(3)[:, None] == 1, np.nan, tracks.pos_m),
        vel_m_s=tracks.vel_m_s,
        payload=tracks.payload,
        gcs_controlled=tracks.gcs_controlled,
    )
    fast = dataclasses.replace(tracks, vel_m_s=np.where(np.arange(3)[:, None] == 2, np.inf, tracks.vel_m_s))
    lost = ally.copy()
    lost[3, 1] = -np.inf  # a drone that is ok with a position that is not
    for a, t in ((ally, bad), (ally, fast), (lost, tracks)):
        with pytest.raises(ValueError, match="not finite"):
            threat(a, ok, t, **kw)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.integers(-3, 12), max_size=12), st.lists(st.integers(-5, 16), max_size=8))
def test_index_rows(track_ids, ids):
    """Rows of ids, absent ones, repeated track ids (the first row) and empty sides."""
    got, want, _, _ = both(index_rows, np.array(track_ids, dtype=np.int64), np.array(ids, dtype=np.int64))
    same(got, want)
    k = len(track_ids)
    tracks = TrackArrays(
        ids=np.array(track_ids, dtype=np.int64),
        pos_m=np.zeros((k, 2)),
        vel_m_s=np.zeros((k, 2)),
        payload=np.zeros(k, dtype=np.int64),
        gcs_controlled=np.zeros(k, dtype=bool),
    )
    assert tracks.index_of(np.array(ids, dtype=np.int64)).tolist() == want.tolist()
    assert tracks.index_of(np.zeros((0,), dtype=np.int64)).shape == (0,)
    for q, i in enumerate(ids):  # what it means
        assert want[q] == (track_ids.index(i) if i in track_ids else -1)


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(0, 9), st.sampled_from([0.0, 0.5, 1.0, 3.0]), st.booleans())
def test_lead_command_and_station_rows(seed, m, speed_of_targets, snap):
    """Targets slower and faster than the drone (no intercept: one tick's lead), as fast, standing,
    at the drone itself and within a tick; drones inside, at and beyond the station radius."""
    rng = np.random.default_rng(seed)
    v_max, dt, radius = 10.0, 1.0, 300.0
    rel = rng.normal(size=(m, 2)) * 10 ** rng.uniform(-1, 3, size=(m, 1))
    vel = rng.normal(size=(m, 2))
    vel = vel / np.maximum(np.linalg.norm(vel, axis=1, keepdims=True), 1e-9) * speed_of_targets * v_max
    if snap and m:
        rel[0] = 0.0
        vel[-1] = 0.0
    got, want, _, _ = both(lead_command, rel, vel, v_max, dt)
    assert want.shape == (m, 2)
    same(got, want, close=not NUMPY_IS_LIBM)  # the kernel's atan2 is libm's: numpy's bits up to AVX2
    station = StationKnobs(station_m=rng.normal(size=2) * 100, radius_m=radius, v_max_m_s=v_max, dt_s=dt)
    pos = station.station_m + rng.normal(size=(m, 2)) * rng.choice([10.0, 300.0, 3000.0])
    if snap and m:
        pos[0] = station.station_m + (radius, 0.0)  # at the radius: inside
        pos[-1] = station.station_m
    same(*both(station_rows, pos, station)[:2])


# -- the drone layer ------------------------------------------------------------------------------


@settings(max_examples=150, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 7), st.integers(0, 6), st.booleans(), st.booleans())
def test_drone_rules(seed, n, k, exact, snap):
    """Effectors and pointing over ticks of engagement (the counters carried by each form), drones
    within and beyond r_N and its margin, exact tracks and uncertain ones, targets on a drone's
    heading, drones not ok, rows without tracks."""
    rng = np.random.default_rng(seed)
    rules = DroneRules(RuleParams(fire_range_m=10.0, escalate_ticks=2, emp_ticks=4), 0.4, math.pi / 2, 1.2, 1.0)
    got_state = Engagement(np.zeros(n, dtype=np.int64), np.full(n, -1, dtype=np.int64))
    want_state = copy.deepcopy(got_state)
    track_ids = rng.permutation(40)[:k].astype(np.int64)
    for _ in range(12):
        pos = rng.normal(size=(k, 2)) * 15
        std = None if exact else np.abs(rng.normal(size=k)) * 4
        if std is not None and k and rng.random() < 0.2:
            std[0] = np.nan
        tracks = TrackArrays(
            ids=track_ids,
            pos_m=pos,
            vel_m_s=np.zeros((k, 2)),
            payload=np.zeros(k, dtype=np.int64),
            gcs_controlled=rng.random(k) < 0.5,
            pos_std_m=std,
        ).rows
        ally = rng.normal(size=(n, 2)) * 15
        rows = (rng.integers(-1, k, n) if k else rng.integers(-1, 2, n)).astype(np.int64)  # >= 0 without tracks too
        heading = rng.uniform(-4, 4, n)
        ok, emp_ok = rng.random(n) < 0.85, rng.random(n) < 0.7
        if snap and k:  # targets straight ahead (a zero turn); drone 0 held at r_N of track 0 (the EMP's bound)
            rows[0], ok[0], emp_ok[0] = 0, True, True
            ally[0] = pos[0] - (10.0, 0.0)
            r = np.maximum(rows, 0)
            heading = np.where(rows >= 0, np.arctan2(pos[r, 1] - ally[:, 1], pos[r, 0] - ally[:, 0]), heading)
        drones = DroneRows(
            pos_m=ally,
            heading_rad=heading,
            eo_rad=rng.uniform(-1.5, 1.5, n),
            ok=ok,
            functional=ok | (rng.random(n) < 0.5),
        )
        fire = rules_fire.compiled()(drones, rows, emp_ok, tracks, got_state, rules.knobs)
        ref = rules_fire.reference(drones, rows, emp_ok, tracks, want_state, rules.knobs)
        same(fire, ref)
        same(got_state, want_state, "engagement")
        bearing = np.arctan2(ref.rel_m[:, 1], ref.rel_m[:, 0])
        same(*both(rules_point, bearing, drones, ref.has, rules.knobs)[:2])


@settings(max_examples=80, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), m=st.integers(0, 70), with_vel=st.booleans())
def test_observe_rows(seed, m, with_vel):
    """Distances from 0 to far beyond the tanh's saturation, -0.0, NaN and infinities."""
    g = np.random.default_rng(seed)
    rel = g.normal(size=(m, 2)) * 10.0 ** g.uniform(-8, 5, size=(m, 1))
    vel = g.normal(size=(m, 2)) * 5.0
    _spoil(g, rel)
    (rows, scales), (rows_r, scales_r), _, _ = both(observe_rows, rel, vel, with_vel)
    assert rows.tobytes() == rows_r.tobytes() and scales.tobytes() == scales_r.tobytes()
    same((rows, scales), (rows_r, scales_r))


@settings(max_examples=200, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(0, 12), k=st.integers(0, 6))
def test_target_rows(seed, n, k):
    """Drones not ok, drones without a row, no tracks at all (rows may still claim one, as an
    operator's order can), -0.0, NaN and infinite positions."""
    g = np.random.default_rng(seed)
    tracks = _tracks(g, k, ids=g.permutation(50)[:k].astype(np.int64))
    ally = g.normal(size=(n, 2)) * 1e3
    _spoil(g, ally, tracks.pos_m, tracks.vel_m_s)
    ok = g.random(n) < 0.8
    rows = g.integers(-1, max(k, 1), n).astype(np.int64)
    same(*both(target_rows, ok, rows, tracks.rows, ally)[:2])


# -- tracks and samples ---------------------------------------------------------------------------


@settings(max_examples=300, deadline=None)
@given(
    st.integers(0, 2**32 - 1),
    st.integers(0, 8),
    st.integers(0, 6),
    st.booleans(),
    st.booleans(),
    st.sampled_from(["shaped", "potential", "paper"]),
    st.booleans(),
)
def test_transition_rows(seed, n, k, rose, snap, reward, repeated_ids):
    """Drones with and without targets, targets gone or kept, kills assessed or inferred from a
    fire while the neutralization count rose, repeated track ids, zero distances."""
    rng = np.random.default_rng(seed)
    pick = (lambda a: np.round(a)) if snap else (lambda a: a)
    ids = rng.choice(12, size=k, replace=repeated_ids).astype(np.int64)
    tracks = _tracks(rng, k, snap, ids=ids)
    ally_pos = pick(rng.normal(0.0, 50.0, (n, 2)))
    if n and k:
        ally_pos[0] = tracks.pos_m[0]  # a drone on its target
    has_target, functional, fired = (rng.random(n) < 0.7), (rng.random(n) < 0.8), (rng.random(n) < 0.5)
    target_id = np.where(has_target, rng.integers(0, 14, n), -1).astype(np.int64)
    rel_t = pick(rng.normal(0.0, 30.0, (n, 2)))
    decided = Decided(has_target=has_target, target_id=target_id, fired=fired, rel_m=rel_t)
    rewards = rng.normal(size=n) if reward == "paper" else np.zeros(0)
    nxt = NextTick(
        functional=functional,
        pos_m=ally_pos,
        rewards=rewards,
        killed_ids=rng.choice(14, size=rng.integers(0, 3), replace=False).astype(np.int64),
        neutralized_rose=rose,
    )
    knobs = RewardKnobs(kind=REWARD_KINDS[reward], kill_bonus=2.0, v_step_m=10.0, gamma=0.95)
    got, want, _, _ = both(transition_rows, decided, nxt, tracks.rows, knobs)
    same(got, want)
    for q, d in enumerate(want.drone):  # what it means
        assert has_target[d] and functional[d]
        assert want.killed[q] or decided.target_id[d] in tracks.ids  # a kill, or its track still there
        d1 = float(np.hypot(*rel_t[d]))
        d2 = 0.0 if want.killed[q] else float(np.hypot(*want.rel_m[q]))
        if reward == "shaped":  # progress Phi' - Phi with Phi = -d / v_step, or the kill bonus
            assert want.reward[q] == (2.0 if want.killed[q] else pytest.approx((d1 - d2) / 10.0, rel=1e-9, abs=1e-9))
        if reward == "potential":  # gamma Phi' - Phi, and Phi = 0 once the target is destroyed
            bonus = 2.0 if want.killed[q] else 0.0
            assert want.reward[q] == pytest.approx(bonus + (d1 - 0.95 * d2) / 10.0, rel=1e-9, abs=1e-9)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), k=st.integers(0, 12))
def test_confirmed_tracks(seed, k):
    """Confirmed rows, RMS errors (a negative, -0.0 or NaN variance sum included), dtypes; and
    ``from_tracker`` of a snapshot, through it, as of any other track view."""
    import types

    g = np.random.default_rng(seed)
    cov = g.normal(size=(k, 4, 4))
    for q in range(k):
        pick = g.integers(4)
        if pick == 0:
            cov[q, 0, 0] = cov[q, 1, 1] = -0.0
        elif pick == 1:
            cov[q, 1, 1] = np.nan
    snap = TrackerRows(
        ids=g.integers(0, 100, k),
        pos_m=g.normal(size=(k, 2)) * 1e3,
        vel_m_s=g.normal(size=(k, 2)),
        payload=g.integers(-1, 4, k),
        gcs_controlled=g.random(k) < 0.5,
        cov=cov,
        confirmed=g.random(k) < 0.7,
    )
    got, want, _, _ = both(confirmed_tracks, snap)
    for x, y in zip(got, want):
        assert x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes()  # NaN's bits too
    view = from_tracker(types.SimpleNamespace(**snap._asdict()))
    for name, v in zip(want._fields, want):
        assert getattr(view, name).tobytes() == v.tobytes() == getattr(view.rows, name).tobytes(), name
    assert len(from_tracker(types.SimpleNamespace(**snap._asdict()), confirmed_only=False)) == k


# -- the buffers ----------------------------------------------------------------------------------


def _buffers(g, cap, n_obs, fill):
    b = Buffer(cap, n_obs)
    m = int(fill)
    b.add(
        obs=g.normal(size=(m, n_obs)),
        act=g.normal(size=(m, 3)),
        rew=g.normal(size=m),
        rew_h=g.normal(size=m),
        next_obs=g.normal(size=(m, n_obs)),
        done=(g.random(m) < 0.3).astype(float),
    )
    return b


@pytest.mark.parametrize("n_obs", [5, 7])
def test_ring_add_route_samples_and_ring_gather(n_obs):
    """A tick's samples into the rings (across their wrap), with and without reward advice, NaN
    and -0.0 among the values; a batch's rows of both."""
    g = np.random.default_rng(n_obs)
    slots_h, slots_a = _buffers(g, 9, n_obs, 4).slots, _buffers(g, 9, n_obs, 7).slots
    ptr_h = ptr_a = 0
    for _ in range(25):
        m = int(g.integers(0, 7))
        obs = g.normal(size=(m, n_obs)).astype(np.float32)
        _spoil(g, obs)
        samples = Samples(
            obs=obs,
            act=g.normal(size=(m, 3)).astype(np.float32),
            rew=g.normal(size=m) * 1e3,
            next_obs=g.normal(size=(m, n_obs)).astype(np.float32),
            done=g.random(m) < 0.3,
            source=g.integers(0, 4, m).astype(np.int8),
        )
        graded = g.random(m) < 0.5
        command = np.stack((g.uniform(-0.5, 1.5, int(graded.sum())), g.uniform(-7, 7, int(graded.sum()))), axis=1)
        if g.random() < 0.3:
            command = np.zeros((0, 2))  # no expert to grade them
        advice = Advice(graded=graded, command=command, neg_scale=np.float32(-float(g.choice([0.25, 1.0, 3.7]))))
        got, want, got_args, want_args = both(route_samples, samples, advice, slots_h, ptr_h, slots_a, ptr_a)
        assert got == want and all(type(x) is int for x in want)
        slots_h, slots_a = want_args[2], want_args[4]
        if NUMPY_IS_LIBM or not command.size:
            same(got_args[2], slots_h, "B_H")
            same(got_args[4], slots_a, "B_A")
        ptr_h, ptr_a = (ptr_h + want[0]) % 9, (ptr_a + want[1]) % 9
        sel = g.random(m) < 0.6
        rows = Rows(
            samples.obs, samples.act, samples.rew, g.normal(size=m), samples.next_obs, samples.done.astype(np.float32)
        )
        got, want, got_args, want_args = both(ring_add, sel, rows, slots_h, ptr_h)
        assert got == want == int(sel.sum())
        same(got_args[2], want_args[2], "ring_add")
        slots_h, ptr_h = want_args[2], (ptr_h + want) % 9
        for n_h, n_a in ((0, 5), (3, 0), (4, 6), (0, 0)):
            idx_h, idx_a = g.integers(0, 9, n_h), g.integers(0, 9, n_a)
            same(*both(ring_gather, idx_h, idx_a, slots_h, slots_a)[:2])


def test_a_buffer_s_fields_are_views_of_its_slots():
    b = Buffer(4, 5)
    b.add(
        obs=np.ones((2, 5)),
        act=np.ones((2, 3)),
        rew=np.array([1.0, 2.0]),
        rew_h=np.zeros(2),
        next_obs=np.ones((2, 5)),
        done=np.array([0.0, 1.0]),
    )
    assert b.slots["rew"][:2].tolist() == [1.0, 2.0] and b.rew.base is b.slots and b.done.dtype == np.float32
    assert b.state()["obs"].flags.c_contiguous and b.state()["obs"].shape == (2, 5)


# -- the switch -----------------------------------------------------------------------------------


def test_every_kernel_has_a_compiled_twin_of_its_name():
    """Each ``Kernel`` of the policies names a function of ``policies.kernels`` (and the package
    has no kernel without a readable form)."""
    import policies.kernels

    kernels = [value for mod in READABLE_MODULES for value in vars(mod).values() if isinstance(value, Kernel)]
    assert {k.target.partition(":")[2] for k in kernels} == set(policies.kernels.__all__)
    for k in kernels:
        assert k.target == f"policies.kernels:{k.__name__}" and k.compiled() is getattr(policies.kernels, k.__name__)


_TRAIN = """
import json, sys
from policies.train_config import TrainConfig
from policies.training import train
cfg = TrainConfig(link="inproc", observation="tracks", trials=2, learning_starts=200, log_updates=5, seed=3,
                  scenario=sys.argv[1])
r = train(cfg, None)
print(json.dumps({"compiled": r["learner"].compiled, "ticks": r["ticks"], "updates": r["updates"],
                  "log": r["update_log"], "success": r["success_rate_all"]}))
"""

_SCENARIO = """
description: 5 allies vs 3 enemies, otherwise the default scenario (bench train)
allies: {count: [5, 5], spawn_radius_m: [0.0, 300.0]}
enemies: {count: [3, 3], spawn_distance_m: [1500.0, 2500.0], speed_m_s: [3.0, 6.0],
          payload_probs: [0.1, 0.2, 0.3, 0.4], gcs_controlled_prob: 0.5, plan: direct}
"""


@pytest.mark.integration
def test_a_short_training_with_every_readable_form(tmp_path):
    """``CUAS_KERNELS=0``: a short in-process training by every readable form (torch's update, its
    forward pass for acting) gives the compiled training's trials: the same ticks and updates, the
    losses of the first updates to float32 rounding (acting differs in the last bits of the
    actor's commands, the update in the rounding of its sums: docs/learning.md)."""
    (tmp_path / "5v3.yaml").write_text(_SCENARIO)
    runs = {}
    for switch in ("1", "0"):
        env = dict(os.environ, CUAS_KERNELS=switch)
        res = subprocess.run(
            [sys.executable, "-c", _TRAIN, str(tmp_path / "5v3.yaml")],
            env=env,
            capture_output=True,
            text=True,
            timeout=600,
            cwd=os.path.dirname(os.path.dirname(os.path.dirname(__file__))),
        )
        assert res.returncode == 0, res.stderr[-3000:]
        runs[switch] = json.loads(res.stdout.strip().splitlines()[-1])
    compiled, readable = runs["1"], runs["0"]
    assert compiled["compiled"] and not readable["compiled"]
    assert readable["ticks"] == compiled["ticks"] and readable["updates"] == compiled["updates"] > 0
    assert readable["success"] == compiled["success"]
    for a, b in zip(readable["log"], compiled["log"]):
        for key in ("critic_loss", "q"):
            assert a[key] == pytest.approx(b[key], rel=1e-3, abs=1e-5), (a["update"], key)
