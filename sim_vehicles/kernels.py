"""Compiled loops of the world's sensing (numba, compiled once, cached on disk).

Every tick each sensor is tried against every target: in ``overloaded`` ~155 sensors x 150
targets. The array code made a dozen passes over the ~23,000 pairs (differences, squared
distances, four masks, the indices, the field-of-view test, the draws, the noise), ~2 ms a tick
on machine A. Here:

- ``count_pairs`` counts the pairs within range and allowed (the number of detection draws);
- ``detect_pairs`` walks them again in the same order with the draws and keeps the detected
  ones (field of view, then the Bernoulli draw), without the ~23,000-row arrays in between;
- ``place`` adds the noise h(dp) and reads the payloads.

The arithmetic is the array code's, in the same order (no ``fastmath``: no fused multiply-add, no
reassociation), so the detections are the same bits (``tests/sim_vehicles/test_kernels.py``).
The headings' cosines and sines stay in numpy (computed per sensor: numpy's values do not depend
on where in an array a value sits, but need not equal libm's), and so do the random draws, so
the world's random stream is unchanged.

``python -m sim_vehicles.kernels`` compiles them (``make kernels`` does).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_jit = njit(cache=True, error_model="numpy")


@_jit
def count_pairs(sensor_pos, range2, active, target_pos, visible, allowed):
    """How many (sensor, target) pairs are within range and allowed, with the sensor active and
    the target visible: the number of detection draws of the tick."""
    n_s, n_t = allowed.shape
    k = 0
    for s in range(n_s):
        if not active[s]:
            continue
        sx, sy, r2 = sensor_pos[s, 0], sensor_pos[s, 1], range2[s]
        for t in range(n_t):
            dx = target_pos[t, 0] - sx
            dy = target_pos[t, 1] - sy
            if dx * dx + dy * dy <= r2 and allowed[s, t] and visible[t]:
                k += 1
    return k


@_jit
def detect_pairs(sensor_pos, cos_h, sin_h, cos_half_fov, range2, active, target_pos, visible, allowed, u, prob):
    """The pairs of ``count_pairs`` (sensor by sensor, target by target: the order of
    ``np.flatnonzero`` of the pair mask), the ``q``-th drawing ``u[q]``, that are detected: in the
    field of view (``dx cos h + dy sin h >= dist cos(fov / 2)``) and ``u[q] < prob[s]``. Returns
    ``si, ti, dx, dy, dist`` with ``(dx, dy)`` the target minus the sensor."""
    n_s, n_t = allowed.shape
    m = u.shape[0]
    si = np.empty(m, dtype=np.int64)
    ti = np.empty(m, dtype=np.int64)
    dxs = np.empty(m)
    dys = np.empty(m)
    dist = np.empty(m)
    q = 0
    k = 0
    for s in range(n_s):
        if not active[s]:
            continue
        sx, sy, r2 = sensor_pos[s, 0], sensor_pos[s, 1], range2[s]
        c, sn, lim, pr = cos_h[s], sin_h[s], cos_half_fov[s], prob[s]
        for t in range(n_t):
            dx = target_pos[t, 0] - sx
            dy = target_pos[t, 1] - sy
            d2 = dx * dx + dy * dy
            if d2 <= r2 and allowed[s, t] and visible[t]:
                d = math.sqrt(d2)
                if dx * c + dy * sn >= d * lim and u[q] < pr:
                    si[k] = s
                    ti[k] = t
                    dxs[k] = dx
                    dys[k] = dy
                    dist[k] = d
                    k += 1
                q += 1
    return si[:k], ti[:k], dxs[:k], dys[:k], dist[:k]


@_jit
def place(si, ti, dxs, dys, dist, u, target_pos, d_de, d_ae, kind, eo_kind, r_eo_payload, n_allies, target_payload,
          no_payload, truth_ally, truth_enemy):
    """Each detection's reported position ``target + h(dp)`` (``sensors.noise``, same operations
    in the same order), its payload (an EO sensor within ``r_eo_payload`` of an enemy reads it)
    and its cause: ``pos, payload, truth_kind, truth_index``."""
    m = si.shape[0]
    pos = np.empty((m, 2))
    payload = np.empty(m, dtype=np.int64)
    tkind = np.empty(m, dtype=np.int64)
    tindex = np.empty(m, dtype=np.int64)
    for q in range(m):
        t = ti[q]
        d = dist[q]
        if d < 1e-9:  # np.maximum(dist, 1e-9)
            d = 1e-9
        a = (u[q, 0] - 0.5) * d_de / d
        b = (u[q, 1] - 0.5) * d_ae
        dx, dy = dxs[q], dys[q]
        pos[q, 0] = target_pos[t, 0] + (dx * a + dy * b)
        pos[q, 1] = target_pos[t, 1] + (dy * a - dx * b)
        enemy = t >= n_allies
        if enemy and kind[si[q]] == eo_kind and dist[q] <= r_eo_payload:
            payload[q] = target_payload[t]
        else:
            payload[q] = no_payload
        tkind[q] = truth_enemy if enemy else truth_ally
        tindex[q] = t - n_allies if enemy else t
    return pos, payload, tkind, tindex


@_jit
def apply_setpoints(i, stamp_ms, frame, mask, vx, vy, yaw_rate, sp_stamp_ms, mode, guided, sp_vn, sp_ve, sp_yaw_rate,
                    sp_time_s, t_s):
    """Velocity setpoints (SET_POSITION_TARGET_LOCAL_NED rows for allies ``i``, in arrival order)
    applied one after the other, as ``AllyAutopilots.setpoint`` does; returns per row 0 (taken),
    1 (not a LOCAL_NED velocity setpoint) or 2 (NaN) for the caller's counters."""
    n = i.shape[0]
    out = np.zeros(n, dtype=np.uint8)
    for r in range(n):
        m = mask[r]
        if frame[r] != 1 or (m & 24) == 24:
            out[r] = 1
            continue
        if not (math.isfinite(vx[r]) and math.isfinite(vy[r]) and math.isfinite(yaw_rate[r])):
            out[r] = 2
            continue
        a = i[r]
        sp_stamp_ms[a] = stamp_ms[r]
        if mode[a] != guided:
            continue
        sp_vn[a] = 0.0 if m & 8 else vx[r]
        sp_ve[a] = 0.0 if m & 16 else vy[r]
        sp_yaw_rate[a] = 0.0 if m & 2048 else yaw_rate[r]
        sp_time_s[a] = t_s
    return out


@_jit
def apply_commands(i, tick, value, flags, cmd_tick, values, radar_on, fire, radar_bit, fire_mask, lo, hi):
    """Per-tick commands (rows for vehicles ``i``, in arrival order) applied one after the other:
    ``cmd_tick[a] = tick``, ``values[a] = value`` clipped to ``[lo, hi]``, and when ``flags`` is
    given (an ally's CUAS_ALLY_COMMAND) its radar bit and effector bits; returns per row 1 for a
    NaN value (not taken), else 0."""
    n = i.shape[0]
    out = np.zeros(n, dtype=np.uint8)
    for r in range(n):
        v = value[r]
        if not math.isfinite(v):
            out[r] = 1
            continue
        a = i[r]
        cmd_tick[a] = tick[r]
        values[a] = min(max(v, lo), hi)
        if flags.shape[0]:
            radar_on[a] = (flags[r] & radar_bit) > 0
            fire[a] = flags[r] & fire_mask
    return out


@_jit
def batch_layout(n_gr, parts, size, at, ids):
    """The packets of a tick's batch, endpoint by endpoint (``n_gr`` radars, then the allies):
    a radar's head message (block 0), an ally's three (blocks 1, 2, 3), then the endpoint's
    ``parts[e]`` detection messages (block 4, numbered on across endpoints). Row ``r`` of block
    ``b`` starts at ``at[b] + r * size[b]`` of the payload buffer. Returns ``endpoint, msgid,
    pstart, psize`` per packet."""
    n_ep = parts.shape[0]
    total = n_gr + 3 * (n_ep - n_gr)
    for e in range(n_ep):
        total += parts[e]
    endpoint = np.empty(total, dtype=np.int64)
    msgid = np.empty(total, dtype=np.int64)
    pstart = np.empty(total, dtype=np.int64)
    psize = np.empty(total, dtype=np.int64)
    k = 0
    det_row = 0
    for e in range(n_ep):
        if e < n_gr:
            first, last, row = 0, 1, e
        else:
            first, last, row = 1, 4, e - n_gr
        for b in range(first, last):
            endpoint[k] = e
            msgid[k] = ids[b]
            pstart[k] = at[b] + row * size[b]
            psize[k] = size[b]
            k += 1
        for _ in range(parts[e]):
            endpoint[k] = e
            msgid[k] = ids[4]
            pstart[k] = at[4] + det_row * size[4]
            psize[k] = size[4]
            det_row += 1
            k += 1
    return endpoint, msgid, pstart, psize


def compile_all() -> None:
    """Compile (or load from the cache) the kernels with the argument types the world uses."""
    f1, f2, b1 = np.zeros(2), np.zeros((2, 2)), np.ones(2, dtype=bool)
    b2 = np.ones((2, 2), dtype=bool)
    count_pairs(f2, f1, b1, f2, b1, b2)
    detect_pairs(f2, f1, f1, f1, f1, b1, f2, b1, b2, f1, f1)
    i1 = np.zeros(2, dtype=np.int64)
    batch_layout(1, i1, np.ones(5, dtype=np.int64), np.zeros(5, dtype=np.int64), np.zeros(5, dtype=np.int64))
    apply_setpoints(i1, i1, i1, i1, f1, f1, f1, i1, i1, 4, f1, f1, f1, f1, 0.0)
    apply_commands(i1, i1, f1, i1, i1, f1, b1, np.zeros(2, dtype=np.uint8), 1, 30, -np.inf, np.inf)
    place(i1, i1, f1, f1, f1, f2, f2, 1.0, 1.0, i1, 2, 1.0, 1, i1, -1, 0, 1)


if __name__ == "__main__":
    compile_all()
