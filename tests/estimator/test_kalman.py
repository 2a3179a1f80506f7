"""The batched Kalman filter against filterpy's KalmanFilter, and the fusion identity."""

from __future__ import annotations

import numpy as np
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import KalmanFilter

from estimator import kalman
from estimator.config import SensorNoise
from estimator.filters import IMMCV, KalmanCV
from estimator.measurement import H, NoiseVariances, detection_cov, sym2_to_full
from estimator.models import ConstantVelocity


def _filterpy(x0, p0, dt, q):
    kf = KalmanFilter(dim_x=4, dim_z=2)
    kf.x = x0.copy()
    kf.P = p0.copy()
    kf.F = ConstantVelocity.transition(dt)
    kf.Q = Q_discrete_white_noise(dim=2, dt=dt, var=q, block_size=2, order_by_dim=False)
    kf.H = H.copy()
    return kf


def test_q_matches_filterpy():
    for dt in (0.5, 1.0, 2.0):
        q = ConstantVelocity(0.7).noise(dt)
        ref = Q_discrete_white_noise(dim=2, dt=dt, var=0.49, block_size=2, order_by_dim=False)
        np.testing.assert_allclose(q, ref, rtol=0, atol=1e-12)


def test_batched_filter_agrees_with_filterpy_to_1e9():
    rng = np.random.default_rng(1)
    m, dt, steps = 20, 1.0, 40
    noise = SensorNoise()
    x = np.column_stack((rng.uniform(0, 3000, (m, 2)), rng.uniform(-6, 6, (m, 2))))
    p = np.tile(np.diag([30.0, 30.0, 36.0, 36.0]), (m, 1, 1))
    refs = [_filterpy(x[i], p[i], dt, 0.3**2) for i in range(m)]
    filt = KalmanCV(0.3, 6.0)
    st = {"x": x.copy(), "P": p.copy()}
    sensor = np.array([2000.0, 3000.0])
    for _ in range(steps):
        filt.predict(st, dt)
        z = st["x"][:, :2] + rng.normal(0, 5, (m, 2))
        r = detection_cov(np.ascontiguousarray(np.broadcast_to(sensor, z.shape)), z, NoiseVariances.of(noise))
        upd = np.flatnonzero(rng.random(m) < 0.8)
        filt.update(st, upd, z[upd], r[upd])
        rf = sym2_to_full(r)
        for i, kf in enumerate(refs):
            kf.predict()
            if i in upd:
                kf.update(z[i], R=rf[i])
    for i, kf in enumerate(refs):
        np.testing.assert_allclose(st["x"][i], kf.x, rtol=0, atol=1e-9)
        np.testing.assert_allclose(st["P"][i], kf.P, rtol=0, atol=1e-9)


def test_fused_update_equals_sequential_updates():
    rng = np.random.default_rng(2)
    x0 = np.array([[100.0, 200.0, 3.0, -2.0]])
    p0 = np.diag([50.0, 40.0, 9.0, 9.0])[None]
    zs = x0[:, :2] + rng.normal(0, 3, (5, 2))
    sensors = rng.uniform(-2000, 2000, (5, 2))
    rs = detection_cov(sensors, zs, NoiseVariances.of(SensorNoise()))
    zf, rf, count = kalman.fuse_measurements(np.zeros(5, dtype=np.int64), zs, rs, 1)
    assert count[0] == 5
    xb, pb, _, _ = kalman.update(x0, p0, zf, rf)
    kf = _filterpy(x0[0], p0[0], 1.0, 0.0)
    for z, r in zip(zs, sym2_to_full(rs)):
        kf.update(z, R=r)
    np.testing.assert_allclose(xb[0], kf.x, atol=1e-9)
    np.testing.assert_allclose(pb[0], kf.P, atol=1e-9)


def test_imm_with_equal_models_is_the_kalman_filter():
    rng = np.random.default_rng(3)
    m = 6
    z0 = rng.uniform(0, 1000, (m, 2))
    r0 = np.tile([9.0, 0.0, 9.0], (m, 1))
    kf, imm = KalmanCV(0.4, 5.0), IMMCV((0.4, 0.4), 0.1, 5.0)
    a, b = kf.init(z0, r0), imm.init(z0, r0)
    for k in range(10):
        kf.predict(a, 1.0)
        imm.predict(b, 1.0)
        idx = np.arange(m)[k % 2 :: 2] if k % 3 else np.arange(m)
        z = a["x"][idx, :2] + rng.normal(0, 3, (idx.size, 2))
        r = np.tile([9.0, 1.0, 4.0], (idx.size, 1))
        kf.update(a, idx, z, r)
        imm.update(b, idx, z, r)
        np.testing.assert_allclose(b["x"], a["x"], atol=1e-9)
        np.testing.assert_allclose(b["P"], a["P"], atol=1e-9)


def test_imm_prefers_the_manoeuvre_model_in_a_turn():
    imm = IMMCV((0.05, 2.0), 0.05, 5.0)
    st = imm.init(np.zeros((1, 2)), np.array([[1.0, 0.0, 1.0]]))
    pos, vel = np.zeros(2), np.array([5.0, 0.0])
    for k in range(40):
        if k == 20:
            vel = np.array([0.0, 5.0])  # a sharp turn
        pos = pos + vel
        imm.predict(st, 1.0)
        imm.update(st, np.array([0]), pos[None], np.array([[1.0, 0.0, 1.0]]))
        if k == 19:
            assert st["mu"][0, 0] > 0.8
        if k == 21:
            assert st["mu"][0, 1] > 0.5


def test_update_rows_in_place_equals_update_of_the_gathered_rows():
    rng = np.random.default_rng(3)
    x = rng.normal(size=(6, 4))
    a = rng.normal(size=(6, 4, 4))
    p = a @ a.transpose(0, 2, 1) + np.eye(4)
    idx = np.array([4, 1, 2])
    z = rng.normal(size=(3, 2))
    r = np.tile([2.0, 0.3, 1.5], (3, 1))
    want_x, want_p = x.copy(), p.copy()
    want_x[idx], want_p[idx], _, _ = kalman.update(x[idx], p[idx], z, r)
    kalman.update_rows(x, p, idx, z, r)
    np.testing.assert_array_equal(x, want_x)
    np.testing.assert_array_equal(p, want_p)
