"""The measurement model: a detection observes the position, ``z = H x + h(dp)``, ``H = [I 0]``.

The paper's noise ``h(dp)`` (Section V-C) is a range error uniform over ``+-d_DE/2`` along the
line of sight ``u = dp/|dp|`` and a cross-range error ``|dp| d_AE U(-1/2, 1/2)`` along
``v = (u_y, -u_x)``. A uniform over an interval of width ``w`` has variance ``w^2/12``, so

    R = (d_DE^2 / 12) u u^T + ((|dp| d_AE)^2 / 12) v v^T

with ``dp`` taken from the sensor to the detection (the truth is unknown; the difference is
second order). Covariances are stored as ``(K, 3)`` rows ``[xx, xy, yy]`` for speed.
"""

from __future__ import annotations

import numpy as np

from estimator import kernels
from estimator.config import SensorNoise

H = np.hstack((np.eye(2), np.zeros((2, 2))))


def detection_cov(sensor_pos_m: np.ndarray, pos_m: np.ndarray, noise: SensorNoise) -> np.ndarray:
    """R of every detection as ``(K, 3)`` rows ``[xx, xy, yy]``."""
    f = np.ascontiguousarray
    return kernels.detection_cov(f(sensor_pos_m, dtype=float).reshape(-1, 2), f(pos_m, dtype=float).reshape(-1, 2),
                                 noise.d_de_m**2 / 12.0 + noise.min_var_m2, noise.d_ae_rad**2 / 12.0, noise.min_var_m2)


def sym2_to_full(c: np.ndarray) -> np.ndarray:
    """``(K, 3)`` ``[xx, xy, yy]`` to ``(K, 2, 2)``."""
    out = np.empty((c.shape[0], 2, 2))
    out[:, 0, 0] = c[:, 0]
    out[:, 0, 1] = out[:, 1, 0] = c[:, 1]
    out[:, 1, 1] = c[:, 2]
    return out
