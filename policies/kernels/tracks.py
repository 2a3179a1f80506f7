"""The passes over tracks, compiled: their rows (``policies.tracks``), the intercept times and the
threat-weighted cost of the tactics (``policies.tactics``), the heuristic expert's lead pursuit
(``policies.experts.lead_command``) and the samples of a tick (``policies.samples``).

Each function here is the compiled twin of the readable function of the same name in the module
that owns the model; the readable one is the reference (its docstring has the math), the tests
hold this one to it: the same arithmetic in the same order (no ``fastmath``), so the same
numbers (``lead_command``'s angle is libm's ``atan2``: numpy's bits up to AVX2). A twin that takes
or gives NamedTuples enters its loop (``_NAME``) with plain tuples and names what it gives, as in
``policies.kernels.stack`` (``LAYOUT``: the fields the loops were written for).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from policies.samples import Decided, NextTick, Picked, RewardKnobs
from policies.tactics import ThreatKnobs, ThreatScene
from policies.tracks import TrackerRows, TrackRows
from sim_vehicles.kernels.layout import check

TYPES = (TrackRows, TrackerRows, ThreatKnobs, ThreatScene, Decided, NextTick, RewardKnobs, Picked)
LAYOUT = 0xFABF74B7  # layout(TYPES) the loops below were written (and cached) for
check(__name__, TYPES, LAYOUT)

_jit = njit(cache=True, error_model="numpy")


@_jit
def _clip(x, lo, hi):
    """np.clip: NaN stays NaN, a value equal to a bound is kept (with its zero's sign)."""
    if x < lo:
        return lo
    if x > hi:
        return hi
    return x


@_jit
def _maximum(x, lo):
    """np.maximum(x, lo) for ``lo`` >= +0: NaN stays NaN, -0.0 gives +0.0."""
    return x if (x > lo or x != x) else lo


@_jit
def _rows_of(mask):
    """``np.flatnonzero(mask)``."""
    m = 0
    for i in range(mask.shape[0]):
        m += mask[i]
    out = np.empty(m, dtype=np.int64)
    q = 0
    for i in range(mask.shape[0]):
        if mask[i]:
            out[q] = i
            q += 1
    return out


@_jit
def _intercept(rx, ry, vx, vy, s):
    """Smallest tau >= 0 with |rel + v tau| = s tau; inf if none (one row of ``intercept_rows``)."""
    a = (vx * vx + vy * vy) - s * s
    b = 2.0 * (rx * vx + ry * vy)
    c = rx * rx + ry * ry
    disc = b * b - 4.0 * a * c
    ok = disc >= 0.0
    sq = math.sqrt(disc if ok else 0.0)
    quad = abs(a) > 1e-9
    if quad:
        r1 = (-b - sq) / (2.0 * a)
        r2 = (-b + sq) / (2.0 * a)
        r1 = r1 if (ok and r1 >= 0.0) else np.inf
        r2 = r2 if (ok and r2 >= 0.0) else np.inf
        out = r1 if r1 <= r2 else r2
    elif abs(b) > 0:
        out = -c / b if b < 0.0 else np.inf
    else:
        out = 0.0 if c == 0 else np.inf
    if c <= 1e-12:
        out = 0.0
    return out if (math.isfinite(out) and out >= 0.0) else np.inf


@_jit
def intercept_rows(rel_m, vel_m_s, speed_m_s):
    """``policies.tactics.intercept_rows``, compiled."""
    m = rel_m.shape[0]
    out = np.empty(m)
    for k in range(m):
        out[k] = _intercept(rel_m[k, 0], rel_m[k, 1], vel_m_s[k, 0], vel_m_s[k, 1], speed_m_s)
    return out


@_jit
def lead_command(rel_m, vel_m_s, v_max_m_s, dt_s):
    """``policies.experts.lead_command``, compiled."""
    m = rel_m.shape[0]
    out = np.empty((m, 2))
    step = v_max_m_s * dt_s
    for k in range(m):
        tau = _intercept(rel_m[k, 0], rel_m[k, 1], vel_m_s[k, 0], vel_m_s[k, 1], v_max_m_s)
        lead = (tau if (tau >= dt_s or tau != tau) else dt_s) if math.isfinite(tau) else dt_s  # np.maximum
        ax = rel_m[k, 0] + vel_m_s[k, 0] * lead
        ay = rel_m[k, 1] + vel_m_s[k, 1] * lead
        out[k, 0] = _clip(math.sqrt(ax * ax + ay * ay) / step, 0.0, 1.0)
        out[k, 1] = math.atan2(ay, ax)
    return out


@_jit
def index_rows(track_ids, ids):
    """``policies.tracks.index_rows``, compiled. The readable form's algorithm: a stable sort, then a binary search."""
    out = np.full(ids.shape[0], -1, dtype=np.int64)
    k = track_ids.shape[0]
    if k == 0:
        return out
    order = np.argsort(track_ids, kind="mergesort")
    sorted_ids = track_ids[order]
    at = np.searchsorted(sorted_ids, ids)
    for q in range(ids.shape[0]):
        p = min(max(at[q], 0), k - 1)
        if sorted_ids[p] == ids[q]:
            out[q] = order[p]
    return out


@_jit
def row_ids(rows, track_ids):
    """``policies.tactics.row_ids``, compiled."""
    out = np.full(rows.shape[0], -1, dtype=np.int64)
    if track_ids.shape[0]:
        for i in range(rows.shape[0]):
            if rows[i] >= 0:
                out[i] = track_ids[rows[i]]
    return out


@_jit
def _finite_scene(ally_pos_m, ally_ok, tracks):
    """Are the positions of the drones ``ally_ok`` and the tracks' positions and velocities all finite?"""
    for i in range(ally_pos_m.shape[0]):
        if ally_ok[i] and not (math.isfinite(ally_pos_m[i, 0]) and math.isfinite(ally_pos_m[i, 1])):
            return False
    pos, vel = tracks.pos_m, tracks.vel_m_s
    for j in range(pos.shape[0]):
        if not (
            math.isfinite(pos[j, 0])
            and math.isfinite(pos[j, 1])
            and math.isfinite(vel[j, 0])
            and math.isfinite(vel[j, 1])
        ):
            return False
    return True


@_jit
def _threat_cost(ally_pos_m, tracks, current_row, knobs):
    """``policies.tactics.threat_cost``."""
    n = ally_pos_m.shape[0]
    pos, vel, payload = tracks.pos_m, tracks.vel_m_s, tracks.payload
    k = pos.shape[0]
    value = np.empty(k)
    tta = np.empty(k)
    for j in range(k):
        tx, ty = pos[j, 0] - knobs.area_x_m, pos[j, 1] - knobs.area_y_m
        dist = math.sqrt(tx * tx + ty * ty)
        closing = -(vel[j, 0] * tx + vel[j, 1] * ty) / max(dist, 1e-9)
        tta[j] = max(dist - knobs.area_radius_m, 0.0) / max(closing, knobs.v_min_m_s)
        w = 1.0 + (float(payload[j]) if payload[j] >= 0 else knobs.unknown_payload)
        value[j] = w * (1.0 + knobs.t_ref_s / max(tta[j], 1.0))
    cost = np.empty((n, k))
    for i in range(n):
        for j in range(k):
            tau = _intercept(
                pos[j, 0] - ally_pos_m[i, 0], pos[j, 1] - ally_pos_m[i, 1], vel[j, 0], vel[j, 1], knobs.speed_m_s
            )
            tau = min(tau, 1e5)
            cost[i, j] = (tau + (knobs.late_penalty_s if tau >= tta[j] else 0.0)) - knobs.threat_weight_s * value[j]
        c = current_row[i]
        if 0 <= c < k:
            cost[i, c] = cost[i, c] - (knobs.hysteresis_s + knobs.hysteresis_frac * knobs.threat_weight_s * value[c])
    return cost


def threat_scene(
    ally_pos_m: np.ndarray, ally_ok: np.ndarray, tracks: TrackRows, current: np.ndarray, by_id: bool, knobs: ThreatKnobs
) -> ThreatScene:
    """``policies.tactics.threat_scene``, compiled."""
    return ThreatScene._make(_threat_scene(ally_pos_m, ally_ok, tuple(tracks), current, by_id, tuple(knobs)))


@_jit
def _threat_scene(ally_pos_m, ally_ok, tracks, current, by_id, knobs):
    tracks, knobs = TrackRows(*tracks), ThreatKnobs(*knobs)
    if not _finite_scene(ally_pos_m, ally_ok, tracks):
        return False, np.zeros(0, dtype=np.int64), np.zeros((0, 0))
    free = _rows_of(ally_ok)
    if tracks.ids.shape[0] < 2 or free.shape[0] == 0:
        return True, free, np.zeros((0, 0))
    rows = index_rows(tracks.ids, current) if by_id else current
    return True, free, _threat_cost(ally_pos_m, tracks, rows, knobs)


def confirmed_tracks(snapshot: TrackerRows) -> TrackRows:
    """``policies.tracks.confirmed_tracks``, compiled."""
    return TrackRows._make(_confirmed_tracks(tuple(snapshot)))


@_jit
def _confirmed_tracks(snapshot):
    snapshot = TrackerRows(*snapshot)
    ids, pos, vel, cov, confirmed = snapshot.ids, snapshot.pos_m, snapshot.vel_m_s, snapshot.cov, snapshot.confirmed
    k = ids.shape[0]
    m = 0
    for q in range(k):
        if confirmed[q]:
            m += 1
    o_ids, o_pos, o_vel = np.empty(m, dtype=np.int64), np.empty((m, 2)), np.empty((m, 2))
    o_pay, o_rf, o_std = np.empty(m, dtype=np.int64), np.empty(m, dtype=np.bool_), np.empty(m)
    r = 0
    for q in range(k):
        if confirmed[q]:
            o_ids[r] = ids[q]
            o_pos[r, 0], o_pos[r, 1] = pos[q, 0], pos[q, 1]
            o_vel[r, 0], o_vel[r, 1] = vel[q, 0], vel[q, 1]
            o_pay[r] = snapshot.payload[q]
            o_rf[r] = snapshot.gcs_controlled[q]
            o_std[r] = math.sqrt(_maximum(cov[q, 0, 0] + cov[q, 1, 1], 0.0))
            r += 1
    return o_ids, o_pos, o_vel, o_pay, o_rf, o_std


def transition_rows(decided: Decided, nxt: NextTick, tracks_next: TrackRows, reward: RewardKnobs) -> Picked:
    """``policies.samples.transition_rows``, compiled."""
    return Picked._make(_transition_rows(tuple(decided), tuple(nxt), tuple(tracks_next), tuple(reward)))


@_jit
def _transition_rows(decided, nxt, tracks_next, reward):
    decided, nxt, tracks_next, reward = Decided(*decided), NextTick(*nxt), TrackRows(*tracks_next), RewardKnobs(*reward)
    n = decided.has_target.shape[0]
    m = 0
    cand = np.empty(n, dtype=np.int64)
    for d in range(n):
        if decided.has_target[d] and nxt.functional[d]:
            cand[m] = d
            m += 1
    cand = cand[:m]
    row = index_rows(tracks_next.ids, decided.target_id[cand])
    keep = np.zeros(m, dtype=np.bool_)
    kill = np.zeros(m, dtype=np.bool_)
    for q in range(m):
        assessed = False
        for kid in nxt.killed_ids:
            if decided.target_id[cand[q]] == kid:
                assessed = True
                break
        kill[q] = assessed or (row[q] < 0 and decided.fired[cand[q]] and nxt.neutralized_rose)
        keep[q] = row[q] >= 0 or kill[q]
    k = 0
    for q in range(m):
        k += keep[q]
    drone = np.empty(k, dtype=np.int64)
    killed = np.empty(k, dtype=np.bool_)
    rel2 = np.zeros((k, 2))
    vel2 = np.zeros((k, 2))
    rew = np.empty(k)
    rel_t, pos_t, ally_pos = decided.rel_m, tracks_next.pos_m, nxt.pos_m
    j = 0
    for q in range(m):
        if not keep[q]:
            continue
        d = cand[q]
        drone[j] = d
        killed[j] = kill[q]
        r = row[q]
        d2 = 0.0
        if r >= 0:
            rel2[j, 0] = pos_t[r, 0] - ally_pos[d, 0]
            rel2[j, 1] = pos_t[r, 1] - ally_pos[d, 1]
            vel2[j, 0] = tracks_next.vel_m_s[r, 0]
            vel2[j, 1] = tracks_next.vel_m_s[r, 1]
            d2 = math.sqrt(rel2[j, 0] * rel2[j, 0] + rel2[j, 1] * rel2[j, 1])
        if reward.kind == 0:
            rew[j] = nxt.rewards[d]
        elif reward.kind == 1:
            if kill[q]:
                rew[j] = reward.kill_bonus
            else:
                d1 = math.sqrt(rel_t[d, 0] * rel_t[d, 0] + rel_t[d, 1] * rel_t[d, 1])
                rew[j] = (d1 - d2) / reward.v_step_m
        else:
            d1 = math.sqrt(rel_t[d, 0] * rel_t[d, 0] + rel_t[d, 1] * rel_t[d, 1])
            if kill[q]:
                rew[j] = reward.kill_bonus + d1 / reward.v_step_m
            else:
                rew[j] = (d1 - reward.gamma * d2) / reward.v_step_m
        j += 1
    return drone, killed, rel2, vel2, rew
