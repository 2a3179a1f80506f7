"""Compiled loops of the world's sensing (numba, compiled once, cached on disk).

Every tick each sensor is tried against every target: in ``overloaded`` ~155 sensors x 150
targets, and the array code made a dozen passes over the ~23,000 pairs (differences, squared
distances, four masks, the indices, the field-of-view test), ~2 ms a tick on machine A. This
loop makes one pass, with the same arithmetic in the same order (no ``fastmath``: no fused
multiply-add, no reassociation), so the pairs and their values are the same bits. The headings'
cosines and sines stay in numpy (computed per sensor: numpy's values do not depend on where in
an array a value sits, but need not equal libm's), and so do the random draws, so the world's
random stream is unchanged.

``python -m sim_vehicles.kernels`` compiles it (``make kernels`` does).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_jit = njit(cache=True, error_model="numpy")


@_jit
def sense_pairs(sensor_pos, cos_h, sin_h, cos_half_fov, range2, active, target_pos, visible, allowed):
    """The (sensor, target) pairs within range, allowed, with the sensor active and the target
    visible, sensor by sensor and target by target (the order of ``np.flatnonzero`` of the
    pair mask): ``si, ti, dx, dy, dist, in_fov`` with ``(dx, dy)`` the target minus the sensor
    and ``in_fov`` the field-of-view test ``dx cos h + dy sin h >= dist cos(fov / 2)``."""
    n_s, n_t = allowed.shape
    cap = n_s * n_t
    si = np.empty(cap, dtype=np.int64)
    ti = np.empty(cap, dtype=np.int64)
    dxs = np.empty(cap)
    dys = np.empty(cap)
    dist = np.empty(cap)
    fov = np.empty(cap, dtype=np.bool_)
    k = 0
    for s in range(n_s):
        if not active[s]:
            continue
        sx, sy, r2 = sensor_pos[s, 0], sensor_pos[s, 1], range2[s]
        c, sn, lim = cos_h[s], sin_h[s], cos_half_fov[s]
        for t in range(n_t):
            dx = target_pos[t, 0] - sx
            dy = target_pos[t, 1] - sy
            d2 = dx * dx + dy * dy
            if d2 <= r2 and allowed[s, t] and visible[t]:
                d = math.sqrt(d2)
                si[k] = s
                ti[k] = t
                dxs[k] = dx
                dys[k] = dy
                dist[k] = d
                fov[k] = dx * c + dy * sn >= d * lim
                k += 1
    return si[:k], ti[:k], dxs[:k], dys[:k], dist[:k], fov[:k]


def compile_all() -> None:
    """Compile (or load from the cache) the kernels with the argument types the world uses."""
    f1, f2, b1 = np.zeros(2), np.zeros((2, 2)), np.ones(2, dtype=bool)
    sense_pairs(f2, f1, f1, f1, f1, b1, f2, b1, np.ones((2, 2), dtype=bool))


if __name__ == "__main__":
    compile_all()
