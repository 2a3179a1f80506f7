"""Track filters: the state each track carries and how it is predicted and updated, batched.

A filter keeps its per-track arrays in a dict (first axis = track) so that the tracker can add
and delete tracks without knowing what is inside. Two filters:

- ``KalmanCV``: one constant-velocity Kalman filter per track (``x`` (M, 4), ``P`` (M, 4, 4)).
- ``IMMCV``: an interacting-multiple-model filter of two constant-velocity models with a quiet
  and a manoeuvre process noise (Blom and Bar-Shalom 1988). Per tick, with mode probabilities
  ``mu`` and the Markov matrix ``Pi``:

      c_j = sum_i Pi_ij mu_i,   mu_ij = Pi_ij mu_i / c_j                      (mixing)
      x0_j = sum_i mu_ij x_i,   P0_j = sum_i mu_ij (P_i + (x_i - x0_j)(x_i - x0_j)^T)
      x_j, P_j <- KF predict/update of model j from x0_j, P0_j
      mu_j <- c_j N(y_j; 0, S_j) / sum                                         (mode update)
      x = sum_j mu_j x_j,       P = sum_j mu_j (P_j + (x_j - x)(x_j - x)^T)    (output)

  Mixing happens in ``predict``, the mode update in ``update``; tracks without a detection keep
  ``mu`` = ``c``.
"""

from __future__ import annotations

import numpy as np

from estimator import kalman
from estimator.measurement import H, sym2_to_full
from estimator.models import ConstantVelocity

State = dict[str, np.ndarray]


def _init_state(z: np.ndarray, r: np.ndarray, speed_std: float) -> tuple[np.ndarray, np.ndarray]:
    n = z.shape[0]
    x = np.zeros((n, 4))
    x[:, :2] = z
    p = np.zeros((n, 4, 4))
    p[:, 0, 0] = r[:, 0]
    p[:, 0, 1] = p[:, 1, 0] = r[:, 1]
    p[:, 1, 1] = r[:, 2]
    p[:, 2, 2] = p[:, 3, 3] = speed_std**2
    return x, p


class KalmanCV:
    """One constant-velocity Kalman filter per track."""

    def __init__(self, accel_std_m_s2: float, init_speed_std_m_s: float) -> None:
        self.model = ConstantVelocity(accel_std_m_s2)
        self.init_speed_std = init_speed_std_m_s

    def empty(self) -> State:
        return {"x": np.zeros((0, 4)), "P": np.zeros((0, 4, 4))}

    def init(self, z: np.ndarray, r: np.ndarray) -> State:
        x, p = _init_state(z, r, self.init_speed_std)
        return {"x": x, "P": p}

    def predict(self, st: State, dt_s: float) -> None:
        st["x"], st["P"] = kalman.predict(st["x"], st["P"], *self.model.matrices(dt_s))

    def update(self, st: State, idx: np.ndarray, z: np.ndarray, r: np.ndarray) -> None:
        c = np.ascontiguousarray  # the kernel's types (no copy when they are)
        kalman.update_rows(st["x"], st["P"], c(idx, dtype=np.int64), c(z, dtype=float), c(r, dtype=float))

    def combined(self, st: State) -> tuple[np.ndarray, np.ndarray]:
        return st["x"], st["P"]

    def inflate(self, st: State, idx: np.ndarray, dv_m_s: float) -> None:
        """Widen the covariance of tracks ``idx`` by a velocity change ``dv`` over one tick."""
        st["P"][idx] += _inflation(dv_m_s)


def _inflation(dv: float) -> np.ndarray:
    return np.diag([dv * dv, dv * dv, dv * dv, dv * dv])


class IMMCV:
    """IMM of two constant-velocity models (quiet and manoeuvre), batched over tracks."""

    def __init__(self, accel_std_m_s2: tuple[float, float], switch_prob: float, init_speed_std_m_s: float) -> None:
        self.models = tuple(ConstantVelocity(a) for a in accel_std_m_s2)
        self.pi = np.array([[1.0 - switch_prob, switch_prob], [switch_prob, 1.0 - switch_prob]])
        self.init_speed_std = init_speed_std_m_s

    def empty(self) -> State:
        return {
            "x": np.zeros((0, 4)),
            "P": np.zeros((0, 4, 4)),
            "xm": np.zeros((0, 2, 4)),
            "Pm": np.zeros((0, 2, 4, 4)),
            "mu": np.zeros((0, 2)),
        }

    def init(self, z: np.ndarray, r: np.ndarray) -> State:
        x, p = _init_state(z, r, self.init_speed_std)
        mu = np.tile([0.5, 0.5], (z.shape[0], 1))
        return {"x": x, "P": p, "xm": np.stack((x, x), axis=1), "Pm": np.stack((p, p), axis=1), "mu": mu}

    def predict(self, st: State, dt_s: float) -> None:
        mu, xm, pm = st["mu"], st["xm"], st["Pm"]
        c = mu @ self.pi  # (M, 2): c_j
        w = self.pi[None, :, :] * mu[:, :, None] / np.maximum(c[:, None, :], 1e-300)  # mu_ij
        x0 = np.einsum("mij,mik->mjk", w, xm)
        dx = xm[:, :, None, :] - x0[:, None, :, :]  # (M, i, j, 4)
        p0 = np.einsum("mij,mikl->mjkl", w, pm) + np.einsum("mij,mijk,mijl->mjkl", w, dx, dx)
        for j, model in enumerate(self.models):  # (the kernels take contiguous arrays)
            x0[:, j], p0[:, j] = kalman.predict(
                np.ascontiguousarray(x0[:, j]), np.ascontiguousarray(p0[:, j]), *model.matrices(dt_s)
            )
        st["xm"], st["Pm"], st["mu"] = x0, p0, c
        self._combine(st)

    def update(self, st: State, idx: np.ndarray, z: np.ndarray, r: np.ndarray) -> None:
        xm, pm = st["xm"][idx], st["Pm"][idx]
        loglik = np.empty((idx.size, 2))
        f = np.ascontiguousarray  # the kernels take contiguous float64 arrays
        z, r = f(z, dtype=float), f(r, dtype=float)
        for j in range(2):
            x, p, y, s = kalman.update(f(xm[:, j]), f(pm[:, j]), z, r)
            xm[:, j], pm[:, j] = x, p
            det = s[:, 0] * s[:, 2] - s[:, 1] ** 2
            d2 = (y[:, 0] ** 2 * s[:, 2] - 2 * y[:, 0] * y[:, 1] * s[:, 1] + y[:, 1] ** 2 * s[:, 0]) / det
            loglik[:, j] = -0.5 * (d2 + np.log(det))
        logw = np.log(np.maximum(st["mu"][idx], 1e-300)) + loglik
        logw -= logw.max(axis=1, keepdims=True)
        w = np.exp(logw)
        mu = w / w.sum(axis=1, keepdims=True)
        st["xm"][idx], st["Pm"][idx], st["mu"][idx] = xm, pm, np.clip(mu, 1e-6, 1.0)
        self._combine(st)

    def inflate(self, st: State, idx: np.ndarray, dv_m_s: float) -> None:
        """Widen every model's covariance of tracks ``idx`` (see ``KalmanCV.inflate``)."""
        st["Pm"][idx] += _inflation(dv_m_s)
        self._combine(st)

    @staticmethod
    def _combine(st: State) -> None:
        mu, xm, pm = st["mu"], st["xm"], st["Pm"]
        x = np.einsum("mj,mjk->mk", mu, xm)
        dx = xm - x[:, None, :]
        st["x"] = x
        st["P"] = np.einsum("mj,mjkl->mkl", mu, pm) + np.einsum("mj,mjk,mjl->mkl", mu, dx, dx)

    def combined(self, st: State) -> tuple[np.ndarray, np.ndarray]:
        return st["x"], st["P"]


class FilterpyCV:
    """The same constant-velocity filter as ``KalmanCV`` through a Python loop of filterpy
    ``KalmanFilter`` objects, one per track: the reference for the agreement test and the
    baseline of ``cuas bench track``."""

    def __init__(self, accel_std_m_s2: float, init_speed_std_m_s: float) -> None:
        from filterpy.kalman import KalmanFilter

        self._kf_class = KalmanFilter
        self.model = ConstantVelocity(accel_std_m_s2)
        self.init_speed_std = init_speed_std_m_s

    def empty(self) -> State:
        return {"x": np.zeros((0, 4)), "P": np.zeros((0, 4, 4)), "kf": np.zeros(0, dtype=object)}

    def init(self, z: np.ndarray, r: np.ndarray) -> State:
        x, p = _init_state(z, r, self.init_speed_std)
        kfs = np.empty(z.shape[0], dtype=object)
        for i in range(z.shape[0]):
            kf = self._kf_class(dim_x=4, dim_z=2)
            kf.x, kf.P = x[i].copy(), p[i].copy()
            kf.H = H.copy()
            kfs[i] = kf
        return {"x": x, "P": p, "kf": kfs}

    def predict(self, st: State, dt_s: float) -> None:
        f, q = self.model.transition(dt_s), self.model.noise(dt_s)
        for i, kf in enumerate(st["kf"]):
            kf.predict(F=f, Q=q)
            st["x"][i], st["P"][i] = kf.x, kf.P

    def update(self, st: State, idx: np.ndarray, z: np.ndarray, r: np.ndarray) -> None:
        rf = sym2_to_full(r)
        for k, i in enumerate(idx):
            kf = st["kf"][i]
            kf.update(z[k], R=rf[k])
            st["x"][i], st["P"][i] = kf.x, kf.P

    def inflate(self, st: State, idx: np.ndarray, dv_m_s: float) -> None:
        for i in idx:
            kf = st["kf"][i]
            kf.P = kf.P + _inflation(dv_m_s)
            st["P"][i] = kf.P

    def combined(self, st: State) -> tuple[np.ndarray, np.ndarray]:
        return st["x"], st["P"]
