"""Compiled loops of the decision stack's per-tick arithmetic (numba, compiled once, cached on disk).

A training tick calls the tactics layer once and the heuristic expert once or twice, each on a
handful of drones and tracks; as numpy array code each call is a few dozen operations on arrays
of 5-15 elements, and their per-call overhead, not the arithmetic, was the cost (about 0.4 ms
for a threat assignment on machine A). These loops do the same arithmetic in the same order, as
``estimator.kernels`` does (no ``fastmath``: no reassociation, no fused multiply-add; numpy's
error model), so they give the same numbers as the array code they replace; the array code is
kept as the reference in ``tests/policies/test_kernels.py``. Only ``+ - * /``, ``sqrt`` and
comparisons are used, with two exceptions. ``tanh`` stays in numpy, whose SIMD version does not
round as libm's does. ``stack_front`` and ``stack_back`` use libm's ``atan2``, ``cos`` and ``sin``:
numpy's are libm's on x86-64 up to AVX2 (the same bits, which ``tests/policies/test_stack.py``
checks), and its AVX-512 versions differ from them in the last bits only; so does
``lead_command`` (``atan2``) and ``route_samples`` (``cos``, ``sin``). ``actor_command``
replaces torch's forward pass, whose bits it cannot reproduce in every case anyway, so it uses
fused multiply-adds, ``exp`` and ``atan2`` (torch's commands to within 2e-7).

- ``intercept_rows``: ``tactics.intercept_time`` for rows of (relative position, velocity);
- ``actor_command``: the actor's forward pass for acting (a torch forward of a few rows is a
  dozen operations of ~20 µs of dispatch each here); unlike the others it does not give torch's
  bits in every case (see its docstring): acting is not reproduced bit for bit from torch's
  forward, training's own forward and backward passes are torch's;
- ``rules_fire`` and ``rules_point``: ``drone.DroneRules.apply``, the effectors and the pointing
  on either side of numpy's ``arctan2`` of the bearings;
- ``stack_front`` and ``stack_back``: ``stack.DecisionStack.act`` on either side of numpy's
  ``tanh`` of the observation and of the AI's and the expert's commands (the supervision, the
  targets, the station keeping, the rules, the clipping, the action rows; its array form is the
  reference in ``tests/policies/test_stack.py``);
- ``index_rows``: ``tracks.TrackArrays.index_of`` (the rows of track ids, three times a tick);
- ``transition_rows``: ``samples.transitions`` up to numpy's ``tanh`` of the observation;
- ``lead_command``: ``experts.Heuristic.act``; ``station_rows``: ``drone.station_motion`` up to
  numpy's ``arctan2`` of its direction;
- ``threat_cost``: the cost matrix of ``tactics.threat`` (threat values, intercept times, the
  late penalty, the hysteresis); its rounds of ``linear_sum_assignment`` stay in Python (a
  microsecond or two each). No kernel here calls a kernel of another file: numba's disk cache
  is keyed on the file of the function alone, so such a call could stay compiled against an
  older version of the other file (hence ``_clip`` and ``_wrap`` here, as in the codec's and the
  world's kernels).

``python -m policies.kernels`` compiles them (``make kernels`` does, with the tracker's).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


_jit = njit(cache=True, error_model="numpy")


@_jit
def _intercept(rx, ry, vx, vy, s):
    """Smallest tau >= 0 with |rel + v tau| = s tau; inf if none (``tactics.intercept_time``)."""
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
def intercept_rows(rel, vel, speed):
    """``intercept_time`` of every row: ``rel`` and ``vel`` (M, 2) -> (M,)."""
    m = rel.shape[0]
    out = np.empty(m)
    for k in range(m):
        out[k] = _intercept(rel[k, 0], rel[k, 1], vel[k, 0], vel[k, 1], speed)
    return out


@_jit
def lead_command(rel, vel, speed, dt):
    """The heuristic expert's commands (``experts.Heuristic``): lead pursuit to the intercept
    point, at least one tick ahead, at the speed ratio that reaches it (M, 2) (speed ratio, angle
    of the aim: libm's ``atan2``, numpy's ``arctan2`` bits up to AVX2)."""
    m = rel.shape[0]
    out = np.empty((m, 2))
    step = speed * dt
    for k in range(m):
        tau = _intercept(rel[k, 0], rel[k, 1], vel[k, 0], vel[k, 1], speed)
        lead = (tau if (tau >= dt or tau != tau) else dt) if math.isfinite(tau) else dt  # np.maximum
        ax = rel[k, 0] + vel[k, 0] * lead
        ay = rel[k, 1] + vel[k, 1] * lead
        out[k, 0] = _clip(math.sqrt(ax * ax + ay * ay) / step, 0.0, 1.0)
        out[k, 1] = math.atan2(ay, ax)
    return out


@_jit
def station_rows(ally_pos, station, radius, speed, dt):
    """``drone.station_motion`` before numpy's ``arctan2``: (vector to the station (N, 2),
    speed ratio (N,): back within ``radius``, zero inside it)."""
    n = ally_pos.shape[0]
    to = np.empty((n, 2))
    ratio = np.empty(n)
    half, step = radius * 0.5, speed * dt
    for i in range(n):
        to[i, 0] = station[0] - ally_pos[i, 0]
        to[i, 1] = station[1] - ally_pos[i, 1]
        d = math.sqrt(to[i, 0] * to[i, 0] + to[i, 1] * to[i, 1])
        ratio[i] = _clip((d - half) / step, 0.0, 1.0) if d > radius else 0.0
    return to, ratio


@_jit
def finite_scene(ally_pos, ally_ok, pos, vel):
    """Are the positions of the drones ``ally_ok`` and the tracks' positions and velocities all finite?"""
    for i in range(ally_pos.shape[0]):
        if ally_ok[i] and not (math.isfinite(ally_pos[i, 0]) and math.isfinite(ally_pos[i, 1])):
            return False
    for j in range(pos.shape[0]):
        if not (math.isfinite(pos[j, 0]) and math.isfinite(pos[j, 1]) and math.isfinite(vel[j, 0])
                and math.isfinite(vel[j, 1])):
            return False
    return True


@_jit
def threat_scene(ally_pos, ally_ok, pos, vel, payload, track_ids, cur, by_id, speed, p_ra_x, p_ra_y, r_ra,
                 t_ref, v_min, late, weight, hyst_s, hyst_frac, unknown):
    """``tactics.threat`` up to its rounds of assignments: whether the scene is finite
    (``finite_scene``), the free drones (the rows of ``ally_ok``), and the cost matrix
    (``threat_cost``; (0, 0) with fewer than two tracks or no free drone) with each drone's
    current target row ``cur``, or, when ``by_id``, the row of its current track id ``cur``
    (``index_rows``). Returns ``finite, free, cost``."""
    n, k = ally_pos.shape[0], pos.shape[0]
    if not finite_scene(ally_pos, ally_ok, pos, vel):
        return False, np.zeros(0, dtype=np.int64), np.zeros((0, 0))
    free = _rows_of(ally_ok)
    if k < 2 or free.shape[0] == 0:
        return True, free, np.zeros((0, 0))
    rows = index_rows(track_ids, cur) if by_id else cur
    return True, free, threat_cost(ally_pos, pos, vel, payload, rows, speed, p_ra_x, p_ra_y, r_ra, t_ref, v_min, late,
                                   weight, hyst_s, hyst_frac, unknown)


@_jit
def row_ids(rows, track_ids):
    """The track id of each row of ``rows`` (-1 for -1, and for every row without tracks): the
    tactics' current targets, by id."""
    out = np.full(rows.shape[0], -1, dtype=np.int64)
    if track_ids.shape[0]:
        for i in range(rows.shape[0]):
            if rows[i] >= 0:
                out[i] = track_ids[rows[i]]
    return out


@_jit
def threat_cost(ally_pos, pos, vel, payload, cur, speed, p_ra_x, p_ra_y, r_ra,
                t_ref, v_min, late, weight, hyst_s, hyst_frac, unknown):
    """The cost matrix (N, K) of ``tactics.threat``: threat values, intercept times, the late
    penalty, and the hysteresis of each drone's current target row ``cur`` (-1: none)."""
    n = ally_pos.shape[0]
    k = pos.shape[0]
    value = np.empty(k)
    tta = np.empty(k)
    for j in range(k):
        tx, ty = pos[j, 0] - p_ra_x, pos[j, 1] - p_ra_y
        dist = math.sqrt(tx * tx + ty * ty)
        closing = -(vel[j, 0] * tx + vel[j, 1] * ty) / max(dist, 1e-9)
        tta[j] = max(dist - r_ra, 0.0) / max(closing, v_min)
        w = 1.0 + (float(payload[j]) if payload[j] >= 0 else unknown)
        value[j] = w * (1.0 + t_ref / max(tta[j], 1.0))
    cost = np.empty((n, k))
    for i in range(n):
        for j in range(k):
            tau = _intercept(pos[j, 0] - ally_pos[i, 0], pos[j, 1] - ally_pos[i, 1], vel[j, 0], vel[j, 1], speed)
            tau = min(tau, 1e5)
            cost[i, j] = (tau + (late if tau >= tta[j] else 0.0)) - weight * value[j]
        c = cur[i]
        if 0 <= c < k:
            cost[i, c] = cost[i, c] - (hyst_s + hyst_frac * weight * value[c])
    return cost


TWO_PI = 2 * math.pi


@_jit
def _clip(x, lo, hi):
    """np.clip: NaN stays NaN, a value equal to a bound is kept (with its zero's sign)."""
    if x < lo:
        return lo
    if x > hi:
        return hi
    return x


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
def _maximum(x, lo):
    """np.maximum(x, lo) for ``lo`` >= +0: NaN stays NaN, -0.0 gives +0.0."""
    return x if (x > lo or x != x) else lo


@_jit
def _wrap(x):
    """``geometry.wrap_angle``: numpy's float remainder is Python's (fmod, then the divisor's sign)."""
    return (x + math.pi) % TWO_PI - math.pi


@_jit
def rules_fire(ally_pos, ally_ok, emp_allowed, target_row, track_pos, track_std, track_ids, track_rf,
               engaged, engaged_id, fire_range, fire_sigmas, margin_max, escalate_ticks, emp_ticks):
    """The effectors of ``DroneRules.apply``: ``engaged`` and ``engaged_id`` (N,) are updated in
    place; returns (rel (N, 2) to the target, zero without one; has; emp; link; spoof). The
    non-EMP effectors cost nothing when they miss: they fire where the target may be within r_N
    (r_N plus the track's error margin); the EMP only within r_N itself, after ``emp_ticks``."""
    n = ally_pos.shape[0]
    k = track_pos.shape[0]
    rel = np.zeros((n, 2))
    has = np.zeros(n, dtype=np.bool_)
    emp = np.zeros(n, dtype=np.bool_)
    link = np.zeros(n, dtype=np.bool_)
    spoof = np.zeros(n, dtype=np.bool_)
    for i in range(n):
        h = target_row[i] >= 0 and ally_ok[i]  # without tracks: a target row, at distance 0
        has[i] = h
        d, m, tid, rf = 0.0, 0.0, -1, False
        if h and k > 0:
            r = target_row[i]
            rel[i, 0] = track_pos[r, 0] - ally_pos[i, 0]
            rel[i, 1] = track_pos[r, 1] - ally_pos[i, 1]
            d = math.sqrt(rel[i, 0] * rel[i, 0] + rel[i, 1] * rel[i, 1])
            m = fire_sigmas * track_std[r]
            m = m if (m < margin_max or m != m) else margin_max  # np.minimum
            tid = track_ids[r]
            rf = track_rf[r]
        in_range = h and d <= fire_range + m
        sure = h and d <= fire_range
        if in_range:
            engaged[i] = engaged[i] + 1 if tid == engaged_id[i] else 1
            engaged_id[i] = tid
        else:
            engaged[i] = 0
            engaged_id[i] = -1
        esc = engaged[i] > escalate_ticks
        link[i] = in_range and (rf or esc)
        spoof[i] = in_range and ((not rf) or esc)
        emp[i] = sure and engaged[i] > emp_ticks and emp_allowed[i]
    return rel, has, emp, link, spoof


@_jit
def rules_point(bearing, heading, eo, has, v_as_dt, v_eo_dt, eo_max):
    """The pointing of ``DroneRules.apply`` from the bearings to the targets (numpy's
    ``arctan2``): heading and EO at the target, a full turn (scan) without one; returns
    (heading_rate, eo_rate)."""
    n = bearing.shape[0]
    heading_rate = np.empty(n)
    eo_rate = np.empty(n)
    turn_scale = max(v_as_dt, 1e-9)
    eo_scale = max(v_eo_dt, 1e-9)
    for i in range(n):
        hr = _clip(_wrap(bearing[i] - heading[i]) / turn_scale, -1.0, 1.0) if has[i] else 1.0
        heading_rate[i] = hr
        new_heading = heading[i] + v_as_dt * hr
        want = _clip(_wrap(bearing[i] - new_heading), -eo_max, eo_max) if has[i] else 0.0
        eo_rate[i] = _clip((want - eo[i]) / eo_scale, -1.0, 1.0)
    return heading_rate, eo_rate


@_jit
def index_rows(track_ids, ids):
    """``TrackArrays.index_of``: the row of each of ``ids`` in ``track_ids``, -1 where absent (the
    array code's algorithm: a stable sort, then a binary search; a repeated id gives its first row)."""
    out = np.full(ids.shape[0], -1, dtype=np.int64)
    k = track_ids.shape[0]
    if k == 0:
        return out
    order = np.argsort(track_ids, kind="mergesort")
    sorted_ids = track_ids[order]
    pos = np.searchsorted(sorted_ids, ids)
    for q in range(ids.shape[0]):
        p = min(max(pos[q], 0), k - 1)
        if sorted_ids[p] == ids[q]:
            out[q] = order[p]
    return out


@_jit
def transition_rows(has_target, functional, target_id, fired, rel_t, track_ids, track_pos, track_vel, ally_pos,
                    killed_ids, rose, shaped, kill_bonus, v_step, ally_rewards):
    """``samples.transitions`` up to the observation: the drones that give a sample (functional
    at t+1, with a target at t whose track is still there, or a kill), whether each is a kill, the
    target's relative position and velocity at t+1 (0 after a kill) and the reward."""
    n = has_target.shape[0]
    m = 0
    cand = np.empty(n, dtype=np.int64)
    for d in range(n):
        if has_target[d] and functional[d]:
            cand[m] = d
            m += 1
    cand = cand[:m]
    row = index_rows(track_ids, target_id[cand])
    keep = np.zeros(m, dtype=np.bool_)
    kill = np.zeros(m, dtype=np.bool_)
    for q in range(m):
        assessed = False
        for kid in killed_ids:
            if target_id[cand[q]] == kid:
                assessed = True
                break
        kill[q] = assessed or (row[q] < 0 and fired[cand[q]] and rose)
        keep[q] = row[q] >= 0 or kill[q]
    k = 0
    for q in range(m):
        k += keep[q]
    drone = np.empty(k, dtype=np.int64)
    killed = np.empty(k, dtype=np.bool_)
    rel2 = np.zeros((k, 2))
    vel2 = np.zeros((k, 2))
    rew = np.empty(k)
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
            rel2[j, 0] = track_pos[r, 0] - ally_pos[d, 0]
            rel2[j, 1] = track_pos[r, 1] - ally_pos[d, 1]
            vel2[j, 0] = track_vel[r, 0]
            vel2[j, 1] = track_vel[r, 1]
            d2 = math.sqrt(rel2[j, 0] * rel2[j, 0] + rel2[j, 1] * rel2[j, 1])
        if not shaped:
            rew[j] = ally_rewards[d]
        elif kill[q]:
            rew[j] = kill_bonus
        else:
            d1 = math.sqrt(rel_t[d, 0] * rel_t[d, 0] + rel_t[d, 1] * rel_t[d, 1])
            rew[j] = (d1 - d2) / v_step
        j += 1
    return drone, killed, rel2, vel2, rew


@_jit
def target_rows(ok, rows, t_pos, t_vel, t_ids, a_pos):
    """``DecisionStack.act``'s targets: ``has = ok & (rows >= 0)``; for those drones the
    target track's position less the drone's, its velocity and its id (zeros and -1 for the
    others, and for every drone when there are no tracks); and the rows ``idx`` of those drones
    with their relative positions and velocities. Returns ``has, rel, vel, target_id, idx,
    rel[idx], vel[idx]``."""
    n, k = ok.shape[0], t_ids.shape[0]
    has = np.empty(n, dtype=np.bool_)
    rel, vel = np.zeros((n, 2)), np.zeros((n, 2))
    target_id = np.full(n, -1, dtype=np.int64)
    m = 0
    for i in range(n):
        has[i] = ok[i] and rows[i] >= 0
        if has[i]:
            m += 1
            if k:
                r = rows[i]
                rel[i, 0], rel[i, 1] = t_pos[r, 0] - a_pos[i, 0], t_pos[r, 1] - a_pos[i, 1]
                vel[i, 0], vel[i, 1] = t_vel[r, 0], t_vel[r, 1]
                target_id[i] = t_ids[r]
    idx = np.empty(m, dtype=np.int64)
    rel_i, vel_i = np.empty((m, 2)), np.empty((m, 2))
    q = 0
    for i in range(n):
        if has[i]:
            idx[q] = i
            rel_i[q, 0], rel_i[q, 1], vel_i[q, 0], vel_i[q, 1] = rel[i, 0], rel[i, 1], vel[i, 0], vel[i, 1]
            q += 1
    return has, rel, vel, target_id, idx, rel_i, vel_i


@_jit
def observe_rows(rel, vel, with_vel):
    """``drone.observe`` before numpy's ``tanh``: the rows (M, 5 or 7, float32) with the
    direction ``(dx, dy) / max(d, 1e-6)`` and the velocity / 10 m/s filled, and the float64
    arguments ``d / 10, d / 100, d / 1000`` (3, M) of the three ``tanh`` columns."""
    m = rel.shape[0]
    out = np.empty((m, 7 if with_vel else 5), dtype=np.float32)
    scales = np.empty((3, m))
    for q in range(m):
        x, y = rel[q, 0], rel[q, 1]
        d = math.sqrt(x * x + y * y)
        s = _maximum(d, 1e-6)
        out[q, 0] = np.float32(x / s)
        out[q, 1] = np.float32(y / s)
        scales[0, q] = d / 10.0
        scales[1, q] = d / 100.0
        scales[2, q] = d / 1000.0
        if with_vel:
            out[q, 5] = np.float32(vel[q, 0] / 10.0)
            out[q, 6] = np.float32(vel[q, 1] / 10.0)
    return out, scales


@_jit
def ring_add(sel, obs, act, rew, rew_h, next_obs, done, b_obs, b_act, b_rew, b_rew_h, b_next, b_done, ptr, cap):
    """``learner.Buffer.add`` of the rows ``sel`` (in order) of a tick's samples: row ``j`` of
    them into slot ``(ptr + j) % cap``, each value as the buffer's float32 keeps it. Returns how
    many rows were written."""
    m = 0
    for q in range(sel.shape[0]):
        if not sel[q]:
            continue
        r = (ptr + m) % cap
        for c in range(obs.shape[1]):
            b_obs[r, c] = obs[q, c]
            b_next[r, c] = next_obs[q, c]
        for c in range(act.shape[1]):
            b_act[r, c] = act[q, c]
        b_rew[r] = np.float32(rew[q])
        b_rew_h[r] = np.float32(rew_h[q])
        b_done[r] = np.float32(done[q])
        m += 1
    return m


@_jit
def route_samples(graded, cmd_h, neg_scale, source, obs, act, rew, next_obs, done, h_obs, h_act, h_rew, h_rew_h, h_next,
                  h_done, h_ptr, h_cap, a_obs, a_act, a_rew, a_rew_h, a_next, a_done, a_ptr, a_cap):
    """Step 2 of the learner's loop for a tick's samples: the reward advice ``r_H`` of the rows
    ``graded`` (``-r_h_scale |a - u_H|^2`` in float32, as numpy's array code computes it, with
    ``u_H = drone.from_command(cmd_h)``, libm's cos and sin, numpy's bits up to AVX2; 0 for the
    other rows); then each sample into the human buffer B_H when its motion came from the expert
    or the operator, into B_A otherwise (``ring_add`` into each). ``neg_scale`` is
    ``-r_h_scale`` as float32. Returns the rows added to B_H and to B_A."""
    m = source.shape[0]
    rew_h = np.zeros(m)
    done32 = np.empty(m, dtype=np.float32)
    human = np.empty(m, dtype=np.bool_)
    ai = np.empty(m, dtype=np.bool_)
    g = 0
    for q in range(m):
        done32[q] = np.float32(done[q])
        human[q] = source[q] == 2 or source[q] == 3  # Source.EXPERT, Source.OPERATOR
        ai[q] = not human[q]
        if graded[q] and cmd_h.shape[0]:
            u0 = np.float32(_clip(cmd_h[g, 0], 0.0, 1.0))
            u1 = np.float32(math.cos(cmd_h[g, 1]))
            u2 = np.float32(math.sin(cmd_h[g, 1]))
            d0, d1, d2 = act[q, 0] - u0, act[q, 1] - u1, act[q, 2] - u2
            rew_h[q] = neg_scale * ((d0 * d0 + d1 * d1) + d2 * d2)
            g += 1
    n_h = ring_add(human, obs, act, rew, rew_h, next_obs, done32, h_obs, h_act, h_rew, h_rew_h, h_next, h_done, h_ptr,
                   h_cap)
    n_a = ring_add(ai, obs, act, rew, rew_h, next_obs, done32, a_obs, a_act, a_rew, a_rew_h, a_next, a_done, a_ptr,
                   a_cap)
    return n_h, n_a


@_jit
def ring_gather(idx_h, idx_a, h_obs, h_act, h_rew, h_rew_h, h_next, h_done, a_obs, a_act, a_rew, a_rew_h, a_next,
                a_done):
    """``learner.sample_batch``'s batch: the rows ``idx_h`` of one buffer (B_H) then the rows
    ``idx_a`` of the other (B_A), field by field as ``Buffer.get`` and ``np.concatenate``
    give them. Returns ``obs, act, rew, rew_h, next_obs, done``."""
    n_h, n = idx_h.shape[0], idx_h.shape[0] + idx_a.shape[0]
    obs, nxt = np.empty((n, h_obs.shape[1]), dtype=np.float32), np.empty((n, h_obs.shape[1]), dtype=np.float32)
    act = np.empty((n, h_act.shape[1]), dtype=np.float32)
    rew, rew_h, done = np.empty(n, dtype=np.float32), np.empty(n, dtype=np.float32), np.empty(n, dtype=np.float32)
    for q in range(n):
        if q < n_h:
            r = idx_h[q]
            s_obs, s_act, s_rew, s_rew_h, s_next, s_done = h_obs, h_act, h_rew, h_rew_h, h_next, h_done
        else:
            r = idx_a[q - n_h]
            s_obs, s_act, s_rew, s_rew_h, s_next, s_done = a_obs, a_act, a_rew, a_rew_h, a_next, a_done
        for c in range(obs.shape[1]):
            obs[q, c] = s_obs[r, c]
            nxt[q, c] = s_next[r, c]
        for c in range(act.shape[1]):
            act[q, c] = s_act[r, c]
        rew[q], rew_h[q], done[q] = s_rew[r], s_rew_h[r], s_done[r]
    return obs, act, rew, rew_h, nxt, done


@_jit
def confirmed_tracks(ids, pos, vel, payload, rf, cov, confirmed):
    """``tracks.from_tracker``'s rows of an estimator snapshot: the confirmed tracks' ids,
    positions, velocities, payloads and RF flags, and their RMS position error
    ``sqrt(max(P_xx + P_yy, 0))`` (np.maximum's +0.0 for -0.0, NaN kept)."""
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
            o_pay[r] = payload[q]
            o_rf[r] = rf[q]
            v = cov[q, 0, 0] + cov[q, 1, 1]
            o_std[r] = math.sqrt(_maximum(v, 0.0))
            r += 1
    return o_ids, o_pos, o_vel, o_pay, o_rf, o_std


@_jit
def stack_front(ok, ai_rows, op_target, t_pos, t_vel, t_ids, t_std, t_rf, a_pos, heading, eo, expert_on,
                station, radius, speed, dt, with_vel, engaged, engaged_id, fire_range, fire_sigmas, margin_max,
                escalate_ticks, emp_ticks, v_as_dt, v_eo_dt, eo_max):
    """``DecisionStack.act`` from the tactics' rows up to numpy's ``tanh`` of the observation:
    the supervision of the assignment (``Supervisor.assignment``: an operator's order for a track
    that exists, else the tactics' row), the targets (``target_rows``), the station keeping of
    ``drone.station_motion``, the observation rows before their ``tanh`` (``observe_rows``), the
    drones the expert flies (``expert_on`` and a target), and the effectors and the pointing of
    ``DroneRules.apply`` (``rules_fire``, ``rules_point``; ``engaged``/``engaged_id`` updated in
    place). The angles are libm's ``atan2``, which gives numpy's ``arctan2`` bits where numpy
    has no SIMD version of it (x86-64 up to AVX2; tests/policies/test_stack.py checks it).
    Returns ``rows, assign_src, has, rel, vel, target_id, idx, rel_i, vel_i, obs_rows, scales,
    station_motion, exp_on, e_idx, emp, link, spoof, fired, fired_ids, heading_rate, eo_rate``."""
    n, k = ok.shape[0], t_ids.shape[0]
    rows = np.empty(n, dtype=np.int64)
    src = np.empty(n, dtype=np.int8)
    any_op = False
    for i in range(n):
        if op_target[i] >= 0:
            any_op = True
    for i in range(n):
        r = -1
        if any_op:  # the first track whose id the order names
            for j in range(k):
                if t_ids[j] == op_target[i]:
                    r = j
                    break
        if r >= 0:
            rows[i], src[i] = r, 3  # Source.OPERATOR
        else:
            rows[i] = ai_rows[i]
            src[i] = 1 if ai_rows[i] >= 0 else 0  # Source.AI, Source.NONE
    has, rel, vel, target_id, idx, rel_i, vel_i = target_rows(ok, rows, t_pos, t_vel, t_ids, a_pos)
    obs_rows, scales = observe_rows(rel_i, vel_i, with_vel)
    to, ratio = station_rows(a_pos, station, radius, speed, dt)
    motion = np.empty((n, 2))
    exp_on = np.empty(n, dtype=np.bool_)
    for i in range(n):
        motion[i, 0] = ratio[i]
        motion[i, 1] = math.atan2(to[i, 1], to[i, 0])
        exp_on[i] = expert_on[i] and has[i]
    e_idx = _rows_of(exp_on)
    emp_allowed = np.ones(n, dtype=np.bool_)
    rel_f, has_f, emp, link, spoof = rules_fire(a_pos, ok, emp_allowed, rows, t_pos, t_std, t_ids, t_rf, engaged,
                                                engaged_id, fire_range, fire_sigmas, margin_max, escalate_ticks,
                                                emp_ticks)
    bearing = np.empty(n)
    fired = np.empty(n, dtype=np.bool_)
    for i in range(n):
        bearing[i] = math.atan2(rel_f[i, 1], rel_f[i, 0])
        fired[i] = emp[i] or link[i] or spoof[i]
    fired_ids = target_id[_rows_of(fired)]
    heading_rate, eo_rate = rules_point(bearing, heading, eo, has_f, v_as_dt, v_eo_dt, eo_max)
    return (rows, src, has, rel, vel, target_id, idx, rel_i, vel_i, obs_rows, scales, motion, exp_on, e_idx,
            emp, link, spoof, fired, fired_ids, heading_rate, eo_rate)


@_jit
def stack_back(motion, idx, cmd, noise, with_noise, ok, exp_on, expert_motion, op_motion, op_on, functional,
               obs_rows, obs_dim):
    """``DecisionStack.act`` after the commands' sources: the AI's commands (plus the exploration
    noise) on the drones with a target, over the station keeping ``motion`` (written in place);
    the supervision of the motion (``Supervisor.motion``: operator > expert > AI, ``Source``
    tags); the speed ratio clipped to [0, 1], the angle wrapped, nothing for a drone that is not
    functional; the network's action rows (``drone.from_command``, libm's ``cos``/``sin``, which
    give numpy's bits where numpy has no SIMD version of them); the observation of every drone
    (the rows ``idx`` from ``obs_rows``, zeros elsewhere). Returns ``values, src, speed_ratio,
    move_angle, action, obs``."""
    n = motion.shape[0]
    for q in range(idx.shape[0]):
        d = idx[q]
        for c in range(2):
            motion[d, c] = cmd[q, c] + noise[d, c] if with_noise else cmd[q, c]
    values = np.empty((n, 2))
    src = np.empty(n, dtype=np.int8)
    speed = np.empty(n)
    angle = np.empty(n)
    action = np.empty((n, 3), dtype=np.float32)
    for i in range(n):
        if op_on[i]:
            a, b, s = op_motion[i, 0], op_motion[i, 1], 3  # Source.OPERATOR
        elif exp_on[i]:
            a, b, s = expert_motion[i, 0], expert_motion[i, 1], 2  # Source.EXPERT
        else:
            a, b, s = motion[i, 0], motion[i, 1], 1 if ok[i] else 0  # Source.AI, Source.NONE
        src[i] = s
        a = _clip(a, 0.0, 1.0)
        b = _wrap(b)
        if not functional[i]:
            a, b = 0.0, 0.0
        values[i, 0], values[i, 1] = a, b
        speed[i], angle[i] = a, b
        action[i, 0] = np.float32(_clip(a, 0.0, 1.0))
        action[i, 1] = np.float32(math.cos(b))
        action[i, 2] = np.float32(math.sin(b))
    obs = np.zeros((n, obs_dim), dtype=np.float32)
    for q in range(idx.shape[0]):
        for c in range(obs_dim):
            obs[idx[q], c] = obs_rows[q, c]
    return values, src, speed, angle, action, obs


@njit(cache=True, error_model="numpy", fastmath={"contract"})
def actor_command(obs, flat, sizes):
    """The actor's commands for observation rows ``obs`` (M, sizes[0]) float32: its MLP
    (``sizes`` = input, hidden..., 3 widths; ``flat`` = every layer's weight (out, in) then bias,
    in ``parameters()`` order, float32) with ReLU between the layers, its head (sigmoid of the
    speed output, the angle outputs normalised), then ``drone.to_command`` -> (M, 2) (speed ratio,
    moving angle). In float32 as torch computes, with fused multiply-adds in the layers' sums
    (``contract``: the hidden layers of a batch give torch's bits here, the small output layer
    and single rows may differ in the last bit, as torch's own kernels differ between CPUs)."""
    m = obs.shape[0]
    n_layers = sizes.shape[0] - 1
    width = 0
    for w in sizes:
        width = max(width, w)
    a = np.zeros((m, width), np.float32)
    b = np.zeros((m, width), np.float32)
    for i in range(m):
        for q in range(sizes[0]):
            a[i, q] = obs[i, q]
    at = 0
    for layer in range(n_layers):
        n_in, n_out = sizes[layer], sizes[layer + 1]
        w_at, b_at = at, at + n_in * n_out
        at = b_at + n_out
        hidden = layer < n_layers - 1
        wt = np.empty((n_in, n_out), np.float32)  # transposed: the inner loop runs over the outputs
        for j in range(n_out):
            for q in range(n_in):
                wt[q, j] = flat[w_at + j * n_in + q]
        acc = np.empty(n_out, np.float32)
        for i in range(m):
            acc[:] = 0.0
            for q in range(n_in):  # each output's sum in input order, the outputs side by side
                x = a[i, q]
                for j in range(n_out):
                    acc[j] = x * wt[q, j] + acc[j]
            for j in range(n_out):
                v = acc[j] + flat[b_at + j]
                b[i, j] = (v if not v < 0 else np.float32(0.0)) if hidden else v
        a, b = b, a
    out = np.empty((m, 2))
    one, floor = np.float32(1.0), np.float32(1e-6)
    for i in range(m):
        sr = one / (one + np.exp(-a[i, 0]))
        norm = max(np.sqrt(a[i, 1] * a[i, 1] + a[i, 2] * a[i, 2]), floor)
        out[i, 0] = min(max(np.float64(sr), 0.0), 1.0)
        out[i, 1] = math.atan2(np.float64(a[i, 2] / norm), np.float64(a[i, 1] / norm))
    return out


def compile_all() -> None:
    """Compile (or load from the cache) every kernel with the argument types the stack uses."""
    f2, i = np.zeros((3, 2)), np.full(3, -1, dtype=np.int64)
    intercept_rows(f2, f2, 10.0)
    finite_scene(f2, np.zeros(3, dtype=np.bool_), f2, f2)
    threat_cost(f2, f2, f2, i, i, 10.0, 0.0, 0.0, 100.0, 300.0, 3.0, 1e4, 1e3, 20.0, 0.25, 2.0)
    threat_scene(f2, np.zeros(3, dtype=np.bool_), f2, f2, i, i.copy(), i.copy(), True, 10.0, 0.0, 0.0, 100.0,
                 300.0, 3.0, 1e4, 1e3, 20.0, 0.25, 2.0)
    row_ids(i, i.copy())
    index_rows(i, i)
    lead_command(f2, f2, 10.0, 1.0)
    station_rows(f2, np.zeros(2), 300.0, 10.0, 1.0)
    b, e = np.zeros(3, dtype=np.bool_), np.zeros(3)
    rules_fire(f2, b, b, i, f2, e, i.copy(), b, i.copy(), i.copy(), 10.0, 2.0, 10.0, 3, 8)
    rules_point(e, e, e, b, 1.0, 1.0, 1.0)
    transition_rows(b, b, i, b, f2, i.copy(), f2, f2, f2, i.copy(), True, True, 2.0, 10.0, e)
    confirmed_tracks(i, f2, f2, i, b, np.zeros((3, 4, 4)), b)
    observe_rows(f2, f2, True)
    target_rows(b, i, f2, f2, i, f2)
    o32, a32, r32 = np.zeros((3, 5), dtype=np.float32), np.zeros((3, 3), dtype=np.float32), np.zeros(3, dtype=np.float32)
    ring_add(b, o32, a32, e, e, o32, r32, o32, a32, r32, r32.copy(), o32.copy(), r32.copy(), 0, 3)
    ring_gather(i[:1] * 0, i[:0], o32, a32, r32, r32, o32, r32, o32, a32, r32, r32, o32, r32)
    route_samples(b, np.zeros((3, 2)), np.float32(-1.0), i.astype(np.int8), o32, a32, e, o32, b, o32, a32, r32, r32.copy(),
                  o32.copy(), r32.copy(), 0, 3, o32.copy(), a32.copy(), r32.copy(), r32.copy(), o32.copy(), r32.copy(), 0, 3)
    z2 = np.zeros((0, 2))
    front = stack_front(b, i, i.copy(), f2, f2, i.copy(), e, b, f2, e, e, b, np.zeros(2), 300.0, 10.0, 1.0, False,
                        i.copy(), i.copy(), 10.0, 2.0, 10.0, 3, 8, 1.0, 1.0, 1.0)
    stack_back(f2.copy(), front[6], z2, z2, False, b, b, f2, f2, b, b, front[9], 5)
    actor_command(np.zeros((1, 5), dtype=np.float32), np.zeros(18, dtype=np.float32), np.array([5, 3], dtype=np.int64))


if __name__ == "__main__":
    compile_all()
