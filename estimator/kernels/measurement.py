"""Compiled ``estimator.measurement``: the detections' covariances."""

from __future__ import annotations

import math

import numpy as np

from estimator.kernels.base import jit


@jit
def detection_cov(sensor_pos_m, pos_m, noise):
    """``measurement.detection_cov``: R of every detection as ``(K, 3)`` rows ``[xx, xy, yy]``."""
    sensor_pos, pos = sensor_pos_m, pos_m
    var_r, var_c_per_m2, min_var = noise.range_m2, noise.cross_per_m2, noise.floor_m2
    k = pos.shape[0]
    out = np.empty((k, 3))
    for i in range(k):
        dx, dy = pos[i, 0] - sensor_pos[i, 0], pos[i, 1] - sensor_pos[i, 1]
        r2 = dx**2 + dy**2
        r = math.sqrt(r2)
        if r > 1e-9:
            ux, uy = dx / r, dy / r
        else:
            ux, uy = 1.0, 0.0
        vc = r2 * var_c_per_m2 + min_var
        out[i, 0] = var_r * ux * ux + vc * uy * uy
        out[i, 1] = (var_r - vc) * ux * uy
        out[i, 2] = var_r * uy * uy + vc * ux * ux
    return out
