"""The measurement model: a detection observes the position, ``z = H x + h(dp)``, ``H = [I 0]``.

The paper's noise ``h(dp)`` (Section V-C) is a range error uniform over ``+-d_DE/2`` along the
line of sight ``u = dp/|dp|`` and a cross-range error ``|dp| d_AE U(-1/2, 1/2)`` along
``v = (u_y, -u_x)``. A uniform over an interval of width ``w`` has variance ``w^2/12``, so

    R = (d_DE^2 / 12) u u^T + ((|dp| d_AE)^2 / 12) v v^T

with ``dp`` taken from the sensor to the detection (the truth is unknown; the difference is
second order), and a floor ``min_var`` added to both variances. Covariances are stored as
``(K, 3)`` rows ``[xx, xy, yy]`` for speed. The compiled kernel is in
``estimator/kernels/measurement.py``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from estimator.config import SensorNoise
from sim_vehicles.compiled import kernel

H = np.hstack((np.eye(2), np.zeros((2, 2))))


class NoiseVariances(NamedTuple):
    """The variances of ``R``: along the line of sight, across it per m^2 of range, and the floor."""

    range_m2: float  # d_DE^2 / 12 + floor
    cross_per_m2: float  # d_AE^2 / 12: the cross-range variance is range^2 times this, plus the floor
    floor_m2: float

    @staticmethod
    def of(noise: SensorNoise) -> NoiseVariances:
        return NoiseVariances(
            float(noise.d_de_m**2 / 12.0 + noise.min_var_m2), float(noise.d_ae_rad**2 / 12.0), float(noise.min_var_m2)
        )


@kernel("estimator.kernels.measurement:detection_cov")
@np.errstate(all="ignore")  # as the kernel: inf and NaN, no warnings
def detection_cov(sensor_pos_m: np.ndarray, pos_m: np.ndarray, noise: NoiseVariances) -> np.ndarray:
    """R of every detection (K, 2) seen from its sensor (K, 2), as ``(K, 3)`` rows ``[xx, xy, yy]``
    (along x where the detection is on its sensor)."""
    dp = pos_m - sensor_pos_m
    r2 = dp[:, 0] ** 2 + dp[:, 1] ** 2
    r = np.sqrt(r2)
    far = r > 1e-9
    safe = np.where(far, r, 1.0)
    ux = np.where(far, dp[:, 0] / safe, 1.0)  # u, the line of sight
    uy = np.where(far, dp[:, 1] / safe, 0.0)
    var_r, var_c = noise.range_m2, r2 * noise.cross_per_m2 + noise.floor_m2
    return np.stack(
        (var_r * ux * ux + var_c * uy * uy, (var_r - var_c) * ux * uy, var_r * uy * uy + var_c * ux * ux), axis=1
    )


def sym2_to_full(c: np.ndarray) -> np.ndarray:
    """``(K, 3)`` ``[xx, xy, yy]`` to ``(K, 2, 2)``."""
    out = np.empty((c.shape[0], 2, 2))
    out[:, 0, 0] = c[:, 0]
    out[:, 0, 1] = out[:, 1, 0] = c[:, 1]
    out[:, 1, 1] = c[:, 2]
    return out
