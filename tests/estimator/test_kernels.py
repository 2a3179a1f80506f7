"""Readable first, compiled second: each compiled kernel of the tracker against its readable form.

Every ``@kernel`` function of ``estimator`` is called in both forms (``Kernel.reference`` and
``Kernel.compiled()``) on the same random inputs, and the results (and, for a kernel that
updates its arguments in place, the arguments) must be the same bit for bit: both forms do the
same arithmetic in the same order. Where a form searches differently (the kernels' grids of
cells instead of every pair) the pairs may come in another order within a detection, and the
test compares them as sets. The values that go through ``log``, ``exp``, ``sin``, ``cos`` or
``arctan2`` are the same bit for bit where numpy's functions are the C library's (numpy's own
AVX-512 ones may differ in the last bits: then within ``ULPS`` units in the last place).

Last, the whole tracker on a short scenario with ``CUAS_KERNELS=0`` (every kernel readable)
against the default (every kernel compiled), each in a process of its own.
"""

from __future__ import annotations

import math
import os
import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from estimator import association, classify, detections, gating, initiator, kalman, lifecycle, measurement, passes
from estimator.association import LIMITS, Candidates
from estimator.classify import log_likelihoods, prior
from estimator.config import SensorNoise
from estimator.detections import ScanArrays
from estimator.lifecycle import LifeRules, ReportRules
from estimator.measurement import NoiseVariances
from estimator.passes import PassRules
from estimator.types import SENSOR_CODES, Detections, Gaussians, TrackStates, Updates, new_tracks
from sim_vehicles.compiled import Kernel

ROOT = Path(__file__).resolve().parents[2]
MODULES = (kalman, gating, association, passes, initiator, classify, measurement, detections, lifecycle)
ULPS = 4


def _libm() -> bool:
    """numpy's log, exp, sin, cos and arctan2 give the C library's bits (numba's ``math``)."""
    x = np.random.default_rng(0).uniform(0.01, 50.0, 2000)
    return all(
        np.array_equal(f(x), np.array([g(v) for v in x]))
        for f, g in ((np.log, math.log), (np.exp, math.exp), (np.sin, math.sin), (np.cos, math.cos))
    ) and np.array_equal(np.arctan2(x, x[::-1]), np.array([math.atan2(a, b) for a, b in zip(x, x[::-1])]))


LIBM = _libm()


def copied(v):
    """``v`` with every array in it copied (in-place kernels get their own)."""
    if isinstance(v, np.ndarray):
        return v.copy()
    if isinstance(v, tuple):
        items = [copied(a) for a in v]
        return type(v)(*items) if hasattr(v, "_fields") else tuple(items)
    return v


def assert_same(a, b, ulps: int = 0, where: str = "") -> None:
    """``a`` and ``b`` equal bit for bit (the same dtypes, NaN where NaN, the same signs of zero);
    within ``ulps`` units in the last place when numpy's transcendental functions are not libm's."""
    if isinstance(a, tuple):
        assert type(a) is type(b) and len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            assert_same(x, y, ulps, f"{where}[{getattr(a, '_fields', range(len(a)))[i]}]")
        return
    if not isinstance(a, np.ndarray):
        assert type(a) is type(b) or {type(a), type(b)} <= {int, bool}, (where, type(a), type(b))
        assert a == b, (where, a, b)
        return
    assert isinstance(b, np.ndarray) and a.dtype == b.dtype and a.shape == b.shape, (where, a.dtype, b.dtype, b.shape)
    if a.dtype.names:
        for name in a.dtype.names:
            assert_same(a[name], b[name], ulps, f"{where}.{name}")
        return
    if a.dtype.kind == "f" and ulps and not LIBM:
        np.testing.assert_array_max_ulp(a, b, ulps)
        return
    np.testing.assert_array_equal(a, b, err_msg=where)
    if a.dtype.kind == "f":
        assert (np.signbit(a) == np.signbit(b))[~np.isnan(a)].all(), where


def both(k: Kernel, *args, ulps: int = 0):
    """Run ``k`` in both forms on copies of ``args``; check the results and the arguments after."""
    ref_args, com_args = copied(args), copied(args)
    want, got = k.reference(*ref_args), k.compiled()(*com_args)
    assert_same(want, got, ulps, k.target)
    assert_same(ref_args, com_args, ulps, k.target + " (arguments)")
    return want


CHECKED = set()


def checks(*names: str):
    """Mark a test as the check of these kernels (``module:function``)."""
    CHECKED.update(names)
    return lambda fn: fn


def test_every_kernel_of_the_estimator_is_checked_here_or_beside_its_component():
    kernels = {v.target for m in MODULES for v in vars(m).values() if isinstance(v, Kernel)}
    elsewhere = {
        "estimator.kernels.initiator:births",  # test_initiator.py
        "estimator.kernels.association:assign_rounds",
    }  # test_association.py
    assert kernels == {"estimator.kernels." + n for n in CHECKED} | elsewhere
    for k in (v for m in MODULES for v in vars(m).values() if isinstance(v, Kernel)):
        assert callable(k.compiled()), k.target


# -- scenes ------------------------------------------------------------------------------------


def _spd(rng, n: int, pos_var: np.ndarray, vel_var: float) -> np.ndarray:
    a = rng.normal(size=(n, 4, 4)) * 0.3
    p = a @ a.transpose(0, 2, 1)
    p[:, 0, 0] += pos_var
    p[:, 1, 1] += pos_var * rng.uniform(0.3, 1.0, n)
    p[:, 2, 2] += vel_var
    p[:, 3, 3] += vel_var
    return 0.5 * (p + p.transpose(0, 2, 1))


def scene(seed: int, n_tracks: int = 25, n_allies: int = 5, n_scans: int = 4, extent_m: float = 3000.0):
    """Tracks (some wide), allies, and detections of them (several scans, some clutter)."""
    rng = np.random.default_rng(seed)
    x = np.column_stack((rng.uniform(0, extent_m, (n_tracks, 2)), rng.uniform(-8, 8, (n_tracks, 2))))
    p = _spd(rng, n_tracks, rng.choice([4.0, 60.0, 900.0], n_tracks), 4.0)
    allies = rng.uniform(0, extent_m, (n_allies, 2))
    pos, scan = [], []
    for s in range(n_scans):
        seen = np.concatenate((x[rng.random(n_tracks) < 0.8, :2], allies[rng.random(n_allies) < 0.7]))
        pos.append(seen + rng.normal(0, 6.0, seen.shape))
        pos.append(rng.uniform(0, extent_m, (rng.integers(0, 6), 2)))  # clutter
        scan += [s] * (pos[-2].shape[0] + pos[-1].shape[0])
    pos = np.concatenate(pos)
    k = pos.shape[0]
    sensor = pos + rng.uniform(-900, 900, (k, 2))
    kind = rng.integers(0, SENSOR_CODES.n_kinds, k)
    dets = Detections(
        pos,
        sensor,
        np.array(scan, dtype=np.int64),
        kind.astype(np.int64),
        rng.integers(-1, 4, k).astype(np.int64),
        rng.permutation(k + 3)[:k].astype(np.int64),
    )
    cov = measurement.detection_cov.reference(sensor, pos, NoiseVariances.of(SensorNoise()))
    return TrackStates(x, p), np.ascontiguousarray(allies), dets, cov


def columns(seed: int, n: int) -> np.ndarray:
    """Track records in every state (hit or not, confirmed, RF heard, misses counted)."""
    rng = np.random.default_rng(seed)
    cols = new_tracks(np.arange(1, n + 1) * 3, 0.0, prior(n))
    cols["hist"] = rng.integers(0, 8, n)
    cols["age"] = rng.integers(0, 6, n)
    cols["hits"] = rng.integers(0, 6, n)
    cols["confirmed"] = rng.random(n) < 0.5
    cols["t_hit"] = rng.uniform(0, 10, n)
    logp = np.log(rng.dirichlet(np.ones(4), n))
    cols["logp"] = logp - np.log(np.exp(logp).sum(axis=1, keepdims=True))
    for f in ("gcs", "hit_now", "rf_now", "onboard"):
        cols[f] = rng.random(n) < 0.5
    cols["rf_miss"] = rng.integers(0, 3, n)
    cols["gr_miss"] = rng.integers(0, 3, n)
    return cols


seeds = st.integers(0, 2**31 - 1)


# -- kalman ------------------------------------------------------------------------------------


@checks("kalman:predict", "kalman:update", "kalman:update_rows", "kalman:fuse_measurements")
@settings(max_examples=40, deadline=None)
@given(seed=seeds, m=st.integers(0, 30), dt=st.sampled_from([1.0, 0.5, 2.0, 0.37]))
def test_kalman(seed, m, dt):
    from estimator.models import ConstantVelocity

    rng = np.random.default_rng(seed)
    states, _, dets, cov = scene(seed, n_tracks=m)
    f, q = ConstantVelocity(0.3).matrices(dt)
    x, p = both(kalman.predict, states.x, states.p, f, q)
    n = min(m, dets.pos_m.shape[0])
    z, r = dets.pos_m[:n], cov[:n]
    both(kalman.update, x[:n], p[:n], z, r)
    idx = rng.permutation(m)[:n].astype(np.int64)
    both(kalman.update_rows, x, p, idx, z, r)
    track = rng.integers(0, max(m, 1), dets.pos_m.shape[0]).astype(np.int64)
    both(kalman.fuse_measurements, track, dets.pos_m, cov, max(m, 1) + 2)  # two tracks without detections


# -- gating ------------------------------------------------------------------------------------


@checks("gating:strip_pairs", "gating:gate")
@settings(max_examples=40, deadline=None)
@given(seed=seeds, gate_chi2=st.floats(1.0, 40.0), holes=st.booleans())
def test_gating(seed, gate_chi2, holes):
    states, allies, dets, cov = scene(seed)
    targets = Gaussians(
        np.concatenate((states.x[:, :2], allies)),
        np.concatenate((gating.pos_cov(states.p), np.zeros((allies.shape[0], 3)))),
    )
    pos = dets.pos_m.copy()
    if holes:  # non-finite detections and targets gate nothing
        pos[::7] = np.nan
        targets.pos_m[::5, 0] = np.inf
    both(gating.gate, Gaussians(pos, cov), targets, gate_chi2, ulps=ULPS)
    radius = np.sqrt(gate_chi2 * (gating.max_eig(cov) + 30.0))
    want = gating.strip_pairs.reference(pos, targets.pos_m, radius)
    got = gating.strip_pairs.compiled()(pos, targets.pos_m, radius)
    assert sorted(zip(*map(np.ndarray.tolist, want))) == sorted(zip(*map(np.ndarray.tolist, got)))
    assert (np.diff(got[0]) >= 0).all()  # detection-major


# -- association -------------------------------------------------------------------------------


@checks("association:min_cost_assignment", "association:assign")
@settings(max_examples=60, deadline=None)
@given(
    seed=seeds,
    n_det=st.integers(1, 40),
    n_col=st.integers(1, 30),
    density=st.floats(0.02, 0.5),
    sparse=st.booleans(),
    ties=st.booleans(),
    dense_limit=st.sampled_from([10_000, 20]),
)
def test_association(seed, n_det, n_col, density, sparse, ties, dense_limit):
    """Unambiguous pairs, stars, one dense problem or clusters (a small ``dense_limit``), columns
    that are their own labels or sparse ones (numbered by rank), tied costs."""
    rng = np.random.default_rng(seed)
    det, col = np.nonzero(rng.random((n_det, n_col)) < density)
    cost = rng.uniform(0, 10, det.size)
    cost = np.round(cost) if ties else cost
    col = col * 10**9 if sparse else col
    a = both(association.assign, Candidates(det, col, cost), n_det, association.Limits(dense_limit, 1e9))
    assert (a.col_of_det >= 0).sum() <= min(n_det, np.unique(col).size)
    m = rng.uniform(-5, 10, (rng.integers(1, 8), rng.integers(1, 8)))
    both(association.min_cost_assignment, np.round(m) if ties else m)


# -- passes ------------------------------------------------------------------------------------


@checks("passes:first_pass", "passes:rescue_pairs", "passes:weak_split", "passes:fused_updates", "passes:mark_updated")
@settings(max_examples=40, deadline=None)
@given(
    seed=seeds,
    n_tracks=st.integers(0, 40),
    n_allies=st.integers(0, 6),
    ally_gate_chi2=st.sampled_from([9.0, 25.0]),
    extent_m=st.sampled_from([3000.0, 300.0]),
)
def test_passes(seed, n_tracks, n_allies, ally_gate_chi2, extent_m):
    """Sparse scenes and crowded ones (ambiguous pairs, clusters for the solver)."""
    states, allies, dets, cov = scene(seed, n_tracks=n_tracks, n_allies=n_allies, extent_m=extent_m)
    det_track = np.full(dets.src.max(initial=0) + 1, -1, dtype=np.int64)
    rules = PassRules(400.0, 16.0, ally_gate_chi2, -2, LIMITS)
    fp = both(passes.first_pass, states, allies, dets, cov, det_track, rules)
    meas, cols = Gaussians(dets.pos_m, cov), columns(seed, n_tracks)
    now, _ = both(passes.weak_split, fp.given, meas, cols, fp.lam, 3.0)
    upd, _, _ = both(passes.fused_updates, now, meas, n_tracks)
    both(passes.mark_updated, upd, now, cols, 7.0, det_track, dets.src)
    cand = np.flatnonzero(~cols["hit_now"]).astype(np.int64)
    both(passes.rescue_pairs, states, cand, 400.0, meas, dets.scan, fp.free, 16.0, ulps=ULPS)


# -- classification, measurement, input -----------------------------------------------------------


@checks("classify:update", "classify:payload_of", "measurement:detection_cov")
@settings(max_examples=40, deadline=None)
@given(seed=seeds, n_tracks=st.integers(1, 30), correct_prob=st.floats(0.3, 0.99))
def test_classify_and_measurement(seed, n_tracks, correct_prob):
    rng = np.random.default_rng(seed)
    _, _, dets, _ = scene(seed, n_tracks=n_tracks)
    k = dets.pos_m.shape[0]
    given = Updates(rng.permutation(k)[: k // 2].astype(np.int64), rng.integers(0, n_tracks, k // 2).astype(np.int64))
    cols = columns(seed, n_tracks)
    both(classify.update, given, dets, cols, SENSOR_CODES, log_likelihoods(correct_prob), ulps=ULPS)
    prob = np.exp(cols["logp"])
    prob[::3] = 0.25  # ties: the first of equals
    both(classify.payload_of, prob, 0.6)
    sensor = dets.sensor_pos_m.copy()
    sensor[::4] = dets.pos_m[::4]  # a detection on its sensor: along x
    both(measurement.detection_cov, sensor, dets.pos_m, NoiseVariances.of(SensorNoise()))


@checks("detections:flatten")
@settings(max_examples=60, deadline=None)
@given(seed=seeds, n_scans=st.integers(0, 8), bad=st.sampled_from(["none", "values", "kind", "lens", "sensor"]))
def test_flatten(seed, n_scans, bad):
    rng = np.random.default_rng(seed)
    lens = rng.integers(0, 6, n_scans).astype(np.int64)
    k = int(lens.sum())
    scans = ScanArrays(
        rng.integers(0, 4, n_scans).astype(np.int64),
        rng.uniform(-1e3, 1e3, (n_scans, 2)),
        lens,
        rng.uniform(-1e3, 1e3, (k, 2)),
        rng.integers(-3, 7, k).astype(np.int64),
    )
    if bad == "values" and k:
        scans.pos_m[rng.integers(0, k, 3)] = [np.nan, 2e7]
    elif bad == "kind" and n_scans:
        scans.kind[-1] = 9
    elif bad == "lens" and n_scans:
        scans.lens[0] += 1
    elif bad == "sensor" and n_scans:
        scans.sensor_pos_m[0, 1] = np.inf
    both(detections.flatten, scans, SENSOR_CODES, 1e7)


# -- life cycle --------------------------------------------------------------------------------


@checks("lifecycle:ground_radar_beams", "lifecycle:life_cycle", "lifecycle:snapshot")
@settings(max_examples=40, deadline=None)
@given(
    seed=seeds,
    n_tracks=st.integers(0, 40),
    merge_chi2=st.sampled_from([0.0, 4.0, 40.0]),
    misses=st.sampled_from([0, 1, 3]),
)
def test_life_cycle(seed, n_tracks, merge_chi2, misses):
    rng = np.random.default_rng(seed)
    states, _, dets, _ = scene(seed, n_tracks=n_tracks, extent_m=1500.0)
    if n_tracks > 1:  # duplicates: tracks next to others
        states.x[1::3] = states.x[::3][: states.x[1::3].shape[0]] + rng.normal(0, 0.5, (states.x[1::3].shape[0], 4))
        states.p[::9, 0, 0] = np.nan  # not finite: deleted
    dets.kind[: dets.kind.size // 2] = SENSOR_CODES.ground_radar  # the first scans' are ground radar detections
    beams = both(lifecycle.ground_radar_beams, dets, SENSOR_CODES, ulps=ULPS)
    rules = LifeRules(3, 2, 1e4, 5.0, misses, 1500.0, misses, 4000.0 * 0.98, 0.02, merge_chi2, 9.0, 1.0, 400.0)
    cols = columns(seed, n_tracks)
    rf = rng.uniform(0, 3000, (rng.integers(0, 3), 2))
    both(lifecycle.life_cycle, cols, states, rf, beams, 6.0, rules)
    both(lifecycle.snapshot, cols, states, np.exp(cols["logp"]), 6.0, ReportRules(0.8, 225.0, 1.0))


# -- the tracker in both forms -----------------------------------------------------------------

_RUN = """
import pickle, sys
from estimator.config import TrackerConfig
from estimator.scenario_run import record
from estimator.tracker import Tracker
from sim_vehicles.params import WorldParams

out = []
for scenario, seed, ticks, fusion in (("decoy", 1, 40, "batch"), ("default", 2, 25, "sequential")):
    tr = Tracker(TrackerConfig(fusion=fusion), WorldParams())
    for td in record(scenario, seed=seed, ticks=ticks, chase_fraction=0.5):
        s = tr.step(td.t_s, td.scans, td.ally_pos_m)
        out.append((s.ids, s.pos_m, s.vel_m_s, s.cov, s.payload, s.payload_prob, s.gcs_controlled, s.confirmed,
                    s.age_ticks, s.hits, s.t_last_update_s, tr.last_detection_track))
    out.append(vars(tr.stats))
sys.stdout.buffer.write(pickle.dumps(out))
"""


def _tracks(kernels: str) -> list:
    env = {**os.environ, "CUAS_KERNELS": kernels, "PYTHONPATH": str(ROOT)}
    res = subprocess.run([sys.executable, "-c", _RUN], cwd=ROOT, env=env, capture_output=True, timeout=600, check=True)
    return pickle.loads(res.stdout)


@pytest.mark.integration  # two processes
def test_the_tracker_with_readable_kernels_tracks_as_with_compiled_ones():
    """A short ``decoy`` run (births, merges, rescues, deletions) and a ``default`` one in
    sequential fusion, with ``CUAS_KERNELS=0`` and without: the same tracks, detection labels
    and counters, bit for bit (the payload probabilities within ``ULPS`` where numpy's ``log``
    and ``exp`` are not the C library's)."""
    readable, compiled = _tracks("0"), _tracks("1")
    assert len(readable) == len(compiled)
    for a, b in zip(readable, compiled):
        if isinstance(a, dict):
            assert a == b
            continue
        for i, (x, y) in enumerate(zip(a, b)):
            assert_same(x, y, ULPS if i == 5 else 0)
    assert readable[-1]["births"] > 0


@pytest.mark.integration  # a process
@pytest.mark.parametrize("value", ["0", "off"])
def test_cuas_kernels_0_runs_the_readable_forms(value):
    """Under ``CUAS_KERNELS=0`` the tracker never imports the compiled kernels (nor numba for them)."""
    code = (
        "import sys; from estimator.tracker import Tracker; Tracker().step(0.0, []);"
        "print('estimator.kernels' in sys.modules)"
    )
    env = {**os.environ, "CUAS_KERNELS": value, "PYTHONPATH": str(ROOT)}
    res = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
    assert res.stdout.strip() == "False", res.stderr[-2000:]
