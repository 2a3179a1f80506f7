"""The measurement model h(dp): hand-worked covariances, Monte Carlo agreement, covariance invariants."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from estimator import kalman
from estimator.config import SensorNoise
from estimator.measurement import NoiseVariances, detection_cov, sym2_to_full
from sim_vehicles.params import WorldParams
from sim_vehicles.sensors import noise as paper_noise

NOISE = NoiseVariances.of(SensorNoise(d_de_m=10.0, d_ae_rad=math.pi / 180.0, min_var_m2=0.0))


def test_covariance_along_x_by_hand():
    r = detection_cov(np.zeros((1, 2)), np.array([[100.0, 0.0]]), NOISE)
    # range error along x: 10^2/12; cross-range along y: (100 * pi/180)^2 / 12
    np.testing.assert_allclose(r[0], [100.0 / 12.0, 0.0, (100.0 * math.pi / 180.0) ** 2 / 12.0], atol=1e-12)


def test_covariance_at_45_degrees_by_hand():
    r = detection_cov(np.array([[10.0, 20.0]]), np.array([[10.0 + 300.0, 20.0 + 300.0]]), NOISE)
    rng2 = 2 * 300.0**2
    var_r, var_c = 100.0 / 12.0, rng2 * (math.pi / 180.0) ** 2 / 12.0
    # u = (1, 1)/sqrt 2: R = var_r u u^T + var_c v v^T
    np.testing.assert_allclose(r[0], [(var_r + var_c) / 2, (var_r - var_c) / 2, (var_r + var_c) / 2], atol=1e-9)


def test_covariance_matches_the_simulated_noise():
    rng = np.random.default_rng(0)
    params = WorldParams()
    n = 200_000
    dp = np.tile([[800.0, -600.0]], (n, 1))  # 1000 m away
    dist = np.linalg.norm(dp, axis=1)
    err = paper_noise(dp, dist, rng.random((n, 2)), params)
    emp = np.cov(err.T)
    r = sym2_to_full(detection_cov(np.zeros((1, 2)), dp[:1], NoiseVariances.of(SensorNoise.from_params(params))))[0]
    np.testing.assert_allclose(emp, r, rtol=0.02, atol=0.02)


coords = st.floats(-5000.0, 5000.0, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(sx=coords, sy=coords, tx=coords, ty=coords)
def test_detection_covariance_is_symmetric_positive_definite(sx, sy, tx, ty):
    r = sym2_to_full(detection_cov(np.array([[sx, sy]]), np.array([[tx, ty]]), NoiseVariances.of(SensorNoise())))[0]
    assert np.all(np.isfinite(r))
    assert np.linalg.eigvalsh(r).min() > 0.0


@settings(max_examples=100, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    pos_var=st.floats(1e-3, 1e4),
    vel_var=st.floats(1e-3, 1e2),
    dist=st.floats(1.0, 4000.0),
)
def test_update_keeps_covariance_symmetric_psd_and_never_grows(seed, pos_var, vel_var, dist):
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(4, 4)) * 0.1
    p = np.diag([pos_var, pos_var, vel_var, vel_var]) + a @ a.T
    x = rng.normal(size=(1, 4)) * 100
    ang = rng.uniform(-math.pi, math.pi)
    z = x[:, :2] + rng.normal(size=(1, 2))
    r = detection_cov(z - dist * np.array([[math.cos(ang), math.sin(ang)]]), z, NoiseVariances.of(SensorNoise()))
    x2, p2, _, _ = kalman.update(x, p[None], z, r)
    p2 = p2[0]
    np.testing.assert_allclose(p2, p2.T, atol=1e-9 * max(1.0, np.abs(p2).max()))
    eig = np.linalg.eigvalsh(p2)
    assert eig.min() > -1e-9 * max(1.0, eig.max())
    # the posterior is never wider than the prior: P - P+ is positive semi-definite
    gap = np.linalg.eigvalsh(p - p2)
    assert gap.min() > -1e-7 * max(1.0, np.abs(p).max())


@settings(max_examples=50, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), dt=st.floats(0.1, 10.0), q=st.floats(0.0, 5.0))
def test_predict_keeps_covariance_symmetric_psd(seed, dt, q):
    from estimator.models import ConstantVelocity

    rng = np.random.default_rng(seed)
    a = rng.normal(size=(3, 4, 4))
    p = a @ a.transpose(0, 2, 1) + 1e-3 * np.eye(4)
    m = ConstantVelocity(q)
    _, p2 = kalman.predict(np.zeros((3, 4)), p, m.transition(dt), m.noise(dt))
    np.testing.assert_allclose(p2, p2.transpose(0, 2, 1), atol=1e-9 * np.abs(p2).max())
    assert np.linalg.eigvalsh(p2).min() > -1e-9 * np.abs(p2).max()
