"""The compiled sensor-target pairs of ``sense``: ``count_pairs``, ``detect_pairs``, ``place`` (the
references are in ``sensors``).

Every sensor is tried against every target (in ``overloaded`` ~155 sensors x 150 targets):
``count_pairs`` counts the detection draws and ``detect_pairs`` walks the pairs again with them,
without the ~23,000-row arrays of the array code in between; ``place`` adds the noise h(dp).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from sim_vehicles.kernels.layout import check
from sim_vehicles.sensors import (
    EO,
    NO_PAYLOAD,
    TRUTH_ALLY,
    TRUTH_ENEMY,
    Boresight,
    Coverage,
    Pairs,
    Placed,
    Readout,
    SensorState,
)

_jit = njit(cache=True, error_model="numpy")
_named = tuple.__new__  # a NamedTuple of values in its field order, without its Python-level __new__ (~0.4 us)

TYPES = (SensorState, Coverage, Readout, Boresight, Pairs, Placed)
LAYOUT = 0x7C7EC677  # layout(TYPES) the loops below were written (and cached) for
check(__name__, TYPES, LAYOUT)


@_jit
def _count_pairs(scene, coverage):
    scene, coverage = SensorState(*scene), Coverage(*coverage)
    n_s, n_t = coverage.pair_allowed.shape
    k = 0
    for s in range(n_s):
        if not scene.sensor_active[s]:
            continue
        sx, sy, r2 = scene.sensor_pos_m[s, 0], scene.sensor_pos_m[s, 1], coverage.range2_m2[s]
        for t in range(n_t):
            dx = scene.target_pos_m[t, 0] - sx
            dy = scene.target_pos_m[t, 1] - sy
            if dx * dx + dy * dy <= r2 and coverage.pair_allowed[s, t] and scene.target_visible[t]:
                k += 1
    return k


def count_pairs(scene: SensorState, coverage: Coverage) -> int:
    return _count_pairs(tuple(scene), tuple(coverage))


@_jit
def _detect_pairs(scene, boresight, coverage, draws):
    scene, boresight, coverage = SensorState(*scene), Boresight(*boresight), Coverage(*coverage)
    n_s, n_t = coverage.pair_allowed.shape
    m = draws.shape[0]
    si = np.empty(m, dtype=np.int64)
    ti = np.empty(m, dtype=np.int64)
    dxs = np.empty(m)
    dys = np.empty(m)
    dist = np.empty(m)
    q = 0
    k = 0
    for s in range(n_s):
        if not scene.sensor_active[s]:
            continue
        sx, sy, r2 = scene.sensor_pos_m[s, 0], scene.sensor_pos_m[s, 1], coverage.range2_m2[s]
        c, sn, lim, pr = boresight.cos_heading[s], boresight.sin_heading[s], coverage.cos_half_fov[s], coverage.prob[s]
        for t in range(n_t):
            dx = scene.target_pos_m[t, 0] - sx
            dy = scene.target_pos_m[t, 1] - sy
            d2 = dx * dx + dy * dy
            if d2 <= r2 and coverage.pair_allowed[s, t] and scene.target_visible[t]:
                d = math.sqrt(d2)
                if dx * c + dy * sn >= d * lim and draws[q] < pr:
                    si[k] = s
                    ti[k] = t
                    dxs[k] = dx
                    dys[k] = dy
                    dist[k] = d
                    k += 1
                q += 1
    return si[:k], ti[:k], dxs[:k], dys[:k], dist[:k]


def detect_pairs(scene: SensorState, boresight: Boresight, coverage: Coverage, draws: np.ndarray) -> Pairs:
    return _named(Pairs, _detect_pairs(tuple(scene), tuple(boresight), tuple(coverage), draws))


@_jit
def _place(target_pos_m, pairs, readout, draws):
    pairs, readout = Pairs(*pairs), Readout(*readout)
    m = pairs.sensor.shape[0]
    n_allies = readout.n_allies
    pos = np.empty((m, 2))
    payload = np.empty(m, dtype=np.int64)
    tkind = np.empty(m, dtype=np.int64)
    tindex = np.empty(m, dtype=np.int64)
    for q in range(m):
        t = pairs.target[q]
        d = pairs.dist_m[q]
        if d < 1e-9:  # np.maximum(dist, 1e-9)
            d = 1e-9
        a = (draws[q, 0] - 0.5) * readout.d_de_m / d
        b = (draws[q, 1] - 0.5) * readout.d_ae_rad
        dx, dy = pairs.dx_m[q], pairs.dy_m[q]
        pos[q, 0] = target_pos_m[t, 0] + (dx * a + dy * b)
        pos[q, 1] = target_pos_m[t, 1] + (dy * a - dx * b)
        enemy = t >= n_allies
        if enemy and readout.kind[pairs.sensor[q]] == EO and pairs.dist_m[q] <= readout.r_eo_payload_m:
            payload[q] = readout.target_payload[t]
        else:
            payload[q] = NO_PAYLOAD
        tkind[q] = TRUTH_ENEMY if enemy else TRUTH_ALLY
        tindex[q] = t - n_allies if enemy else t
    return pos, payload, tkind, tindex


def place(target_pos_m: np.ndarray, pairs: Pairs, readout: Readout, draws: np.ndarray) -> Placed:
    return _named(Placed, _place(target_pos_m, tuple(pairs), tuple(readout), draws))
