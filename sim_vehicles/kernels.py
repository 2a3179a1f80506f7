"""Compiled loops of the world's tick (numba, compiled once, cached on disk): the sensing, the
reward and the motion of ``World.step``, the scripted attacker, and the swarm's bulk intake.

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

The rest of ``World.step`` follows the same rules: ``track_distances`` and ``reward`` (r(x_t,
u_t), the neutralizations, the enemies lost with their GCS's link; a row of the reward summed
with numpy's pairwise summation, ``_pairwise_sum``), ``move_allies``, ``move_enemies`` and
``attacker`` (``attacker.enemy_velocity``). The reward's ``tanh`` and the moving angles' cosines
and sines are numpy's, computed between the kernels; ``hypot`` is libm's on both sides
(``tests/sim_vehicles/test_world_kernels.py`` keeps the array code of the step as reference).

``python -m sim_vehicles.kernels`` compiles them (``make kernels`` does).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_jit = njit(cache=True, error_model="numpy")
TWO_PI = 2.0 * math.pi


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
def _block_sum(a, lo, n):
    """numpy's sum of at most 128 values (``DOUBLE_pairwise_sum``'s leaves): a plain loop below
    8 values, else 8 running sums combined pairwise, then the tail."""
    if n < 8:
        res = 0.0
        for i in range(n):
            res += a[lo + i]
        return res
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = 8
    m = n - n % 8
    while i < m:
        r0 += a[lo + i]
        r1 += a[lo + i + 1]
        r2 += a[lo + i + 2]
        r3 += a[lo + i + 3]
        r4 += a[lo + i + 4]
        r5 += a[lo + i + 5]
        r6 += a[lo + i + 6]
        r7 += a[lo + i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[lo + i]
        i += 1
    return res


@_jit
def _pairwise_sum(a, lo, n):
    """numpy's pairwise summation of ``a[lo:lo + n]``: blocks of at most 128 values, larger
    ranges cut in halves at a multiple of 8 and the halves' sums added. numpy recurses; this
    walks the same tree with a stack (numba's cache does not hold recursive functions)."""
    if n <= 128:
        return _block_sum(a, lo, n)
    los = np.empty(64, dtype=np.int64)
    ns = np.empty(64, dtype=np.int64)
    half = np.empty(64, dtype=np.int64)
    right = np.zeros(64, dtype=np.bool_)
    left = np.empty(64)
    top = 0
    los[0], ns[0] = lo, n
    ret = 0.0
    returning = False
    while top >= 0:
        if not returning:
            m = ns[top]
            if m <= 128:
                ret = _block_sum(a, los[top], m)
                top -= 1
                returning = True
            else:
                h = m // 2
                h -= h % 8
                half[top], right[top] = h, False
                los[top + 1], ns[top + 1] = los[top], h
                top += 1
        elif not right[top]:  # the left half is summed: now the right one
            left[top], right[top] = ret, True
            los[top + 1], ns[top + 1] = los[top] + half[top], ns[top] - half[top]
            top += 1
            returning = False
        else:
            ret = left[top] + ret
            top -= 1
    return ret


@_jit
def track_distances(ally_pos, enemy_pos, scale):
    """``(|dx| + |dy|) / scale`` of every (ally, enemy) pair, the argument of r_tracking's tanh
    (which stays in numpy: its tanh need not equal libm's)."""
    n, ne = ally_pos.shape[0], enemy_pos.shape[0]
    out = np.empty((n, ne))
    for i in range(n):
        for j in range(ne):
            out[i, j] = (abs(ally_pos[i, 0] - enemy_pos[j, 0]) + abs(ally_pos[i, 1] - enemy_pos[j, 1])) / scale
    return out


@_jit
def reward(ally_pos, enemy_pos, f_a, f_e, payload, emp, jam, hack, spoof, immune, e_linked, tanh_d, tanh_u, r_n,
           egcs_pos, r_egcs):
    """r(x_t, u_t) per ally and the neutralizations of the tick (``World.step``, eq. (reward)):
    ``r_track = -sum_j w_ij tanh(d1_ij / s) - f_i tanh(|u^MA| + |u^SR|)`` with ``w_ij = f_i f_j
    l_j`` summed as numpy sums a row, ``r_neut = sum_j w_ij u_ij [hypot(dp_ij) <= r_N]``, an enemy
    hit when some ally's effective effector has it in range, and enemies lost with their GCS's
    link. Returns ``ally_rewards, hit, out_of_link``."""
    n, ne = ally_pos.shape[0], enemy_pos.shape[0]
    rewards = np.empty(n)
    hit = np.zeros(ne, dtype=np.bool_)
    row = np.empty(ne)
    for i in range(n):
        neut = 0
        for j in range(ne):
            w = payload[j] if f_a[i] and f_e[j] else 0
            row[j] = w * tanh_d[i, j]
            eff = emp[i] or (spoof[i] and not immune[j]) or ((jam[i] or hack[i]) and e_linked[j])
            if eff and f_a[i]:
                if math.hypot(ally_pos[i, 0] - enemy_pos[j, 0], ally_pos[i, 1] - enemy_pos[j, 1]) <= r_n:
                    neut += w
                    hit[j] = True
        r_track = -(0.0 + _pairwise_sum(row, 0, ne))
        r_track -= (1.0 if f_a[i] else 0.0) * tanh_u[i]
        rewards[i] = r_track + neut
    out = np.empty(ne, dtype=np.bool_)
    for j in range(ne):
        hit[j] = hit[j] and f_e[j]
        out[j] = e_linked[j] and f_e[j] and (
            math.hypot(enemy_pos[j, 0] - egcs_pos[j, 0], enemy_pos[j, 1] - egcs_pos[j, 1]) > r_egcs)
    return rewards, hit, out


@_jit
def _wrap(x):
    return (x + math.pi) % TWO_PI - math.pi


@_jit
def move_allies(pos, heading, eo, f_a, speed_ratio, cos_ma, sin_ma, heading_rate, eo_rate, v_max, v_as, v_eo, eo_max,
                dt, gcs_pos, r_gc):
    """The allies' motion of ``World.step`` (only the functional ones move) at the moving
    angle's cosine and sine (numpy's), same operations in the same order. Returns ``pos, vel,
    heading, eo, gcs_controlled``."""
    n = pos.shape[0]
    new_pos = np.empty((n, 2))
    vel = np.empty((n, 2))
    new_heading = np.empty(n)
    new_eo = np.empty(n)
    linked = np.empty(n, dtype=np.bool_)
    for i in range(n):
        f = 1.0 if f_a[i] else 0.0
        speed = v_max * speed_ratio[i] * f
        vel[i, 0] = cos_ma[i] * speed
        vel[i, 1] = sin_ma[i] * speed
        new_pos[i, 0] = pos[i, 0] + vel[i, 0] * dt
        new_pos[i, 1] = pos[i, 1] + vel[i, 1] * dt
        new_heading[i] = _wrap(heading[i] + v_as * heading_rate[i] * dt * f)
        e = eo[i] + v_eo * eo_rate[i] * dt * f
        new_eo[i] = min(max(e, -eo_max), eo_max)
        linked[i] = math.hypot(new_pos[i, 0] - gcs_pos[i, 0], new_pos[i, 1] - gcs_pos[i, 1]) <= r_gc
    return new_pos, vel, new_heading, new_eo, linked


@_jit
def move_enemies(pos, vel, limit, speed, f_e, launch_tick, tick, dt, p_ra, r_ra):
    """The enemies' motion of ``World.step`` on the commanded velocity ``vel`` (changed in
    place): with ``limit`` (a command from the red link) NaN read as 0 and the speed held to the
    enemy's own; zero for the dead and the grounded. Returns ``pos, in_area`` (a functional
    enemy within ``r_ra`` of the restricted area)."""
    ne = pos.shape[0]
    new_pos = np.empty((ne, 2))
    in_area = False
    for j in range(ne):
        vx, vy = vel[j, 0], vel[j, 1]
        if limit:
            if vx != vx:
                vx = 0.0
            if vy != vy:
                vy = 0.0
            norm = math.hypot(vx, vy)
            k = min(norm, speed[j]) / max(norm, 1e-12)
            vx *= k
            vy *= k
        if not (f_e[j] and launch_tick[j] <= tick):
            vx = vy = 0.0
        vel[j, 0], vel[j, 1] = vx, vy
        new_pos[j, 0] = pos[j, 0] + vx * dt
        new_pos[j, 1] = pos[j, 1] + vy * dt
        if f_e[j] and math.hypot(new_pos[j, 0] - p_ra[0], new_pos[j, 1] - p_ra[1]) <= r_ra:
            in_area = True
    return new_pos, in_area


@_jit
def attacker(pos, speed, role, f_e, launch_tick, tick, ally_pos, f_a, p_ra, dt, decoy_role, standoff, evade_range):
    """``attacker.enemy_velocity`` (the scripted attacker's command), same operations in the
    same order: straight to the restricted area at most at the enemy's speed; a decoy to its
    stand-off point, or straight away from the nearest functional ally within ``evade_range``."""
    ne, n = pos.shape[0], ally_pos.shape[0]
    vel = np.empty((ne, 2))
    for j in range(ne):
        tx, ty = p_ra[0] - pos[j, 0], p_ra[1] - pos[j, 1]
        dist = math.hypot(tx, ty)
        m = max(dist, 1e-9)
        step = min(speed[j], dist / dt)
        vel[j, 0] = tx / m * step
        vel[j, 1] = ty / m * step
        if role[j] == decoy_role:
            gx = p_ra[0] + -tx / m * standoff - pos[j, 0]
            gy = p_ra[1] + -ty / m * standoff - pos[j, 1]
            gd = math.hypot(gx, gy)
            g = max(gd, 1e-9)
            s = min(speed[j], gd / dt)
            vel[j, 0] = gx / g * s
            vel[j, 1] = gy / g * s
            best = -1
            near = 0.0
            for i in range(n):  # the first nearest functional ally, as np.argmin picks it
                if f_a[i]:
                    d = math.hypot(pos[j, 0] - ally_pos[i, 0], pos[j, 1] - ally_pos[i, 1])
                    if best < 0 or d < near:
                        best, near = i, d
            if best >= 0 and near < evade_range:
                k = max(near, 1e-9)
                vel[j, 0] = (pos[j, 0] - ally_pos[best, 0]) / k * speed[j]
                vel[j, 1] = (pos[j, 1] - ally_pos[best, 1]) / k * speed[j]
        if not (f_e[j] and launch_tick[j] <= tick):
            vel[j, 0] = vel[j, 1] = 0.0
    return vel


@_jit
def _rate(x):
    """np.clip(x, -1, 1) with NaN read as 0 (``AllyActions.sanitized``)."""
    v = float(x)
    if v < -1.0:
        v = -1.0
    elif v > 1.0:
        v = 1.0
    return 0.0 if v != v else v


@_jit
def sanitize(speed_ratio, move_angle, heading_rate, eo_rate, radar_on, emp, jam, spoof, hack, gr_rate):
    """``AllyActions.sanitized``'s values (arrays of one length, but ``gr_rate``): the rates
    clipped to [-1, 1] with NaN read as 0, the speed ratio at least +0, the moving angle wrapped
    (NaN and infinities read as 0), the flags ``> 0.5``, as numpy computes them (np.clip keeps
    a zero's sign; np.maximum(-0.0, 0.0) is +0.0)."""
    n = speed_ratio.shape[0]
    sr, ma, hr, eo = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    flags = np.empty((5, n), dtype=np.bool_)
    for i in range(n):
        v = _rate(speed_ratio[i])
        sr[i] = v if v > 0.0 else 0.0
        hr[i] = _rate(heading_rate[i])
        eo[i] = _rate(eo_rate[i])
        a = _wrap(float(move_angle[i]))
        ma[i] = 0.0 if a != a else a
        flags[0, i] = radar_on[i] > 0.5
        flags[1, i] = emp[i] > 0.5
        flags[2, i] = jam[i] > 0.5
        flags[3, i] = spoof[i] > 0.5
        flags[4, i] = hack[i] > 0.5
    gr = np.empty(gr_rate.shape[0])
    for g in range(gr_rate.shape[0]):
        gr[g] = _rate(gr_rate[g])
    return sr, ma, hr, eo, flags, gr


@_jit
def step_actions(speed_ratio, move_angle, heading_rate, eo_rate, radar_on, emp, jam, spoof, hack, gr_rate, f_a, ally_pos,
                 enemy_pos, scale):
    """``World.step`` up to its first numpy functions, when no ally is out of its GCS's range
    (no recall): ``sanitize``, the EMP of the functional allies alone, ``track_distances`` and
    the argument ``|u^MA| + |u^SR|`` of the control term's tanh. Returns ``sr, ma, hr, eo,
    flags, gr`` (``sanitize``'s, the EMP flags masked) and ``d, u``."""
    sr, ma, hr, eo, flags, gr = sanitize(speed_ratio, move_angle, heading_rate, eo_rate, radar_on, emp, jam, spoof, hack,
                                         gr_rate)
    n = sr.shape[0]
    u = np.empty(n)
    for i in range(n):
        flags[1, i] = flags[1, i] and f_a[i]
        u[i] = abs(ma[i]) + abs(sr[i])
    return sr, ma, hr, eo, flags, gr, track_distances(ally_pos, enemy_pos, scale), u


@_jit
def step_motion(ally_pos, enemy_pos, f_a, f_e, payload, flags, immune, e_linked, tanh_d, tanh_u, r_n, egcs_pos, r_egcs,
                emp_used, destroyed, heading, eo, speed_ratio, cos_ma, sin_ma, heading_rate, eo_rate, v_max, v_as, v_eo,
                eo_max, dt, gcs_pos, r_gc, gr_pos, gr_heading, v_gr, gr_rate, vel, limit, speed, launch_tick, tick, p_ra,
                r_ra):
    """``World.step`` from its tanh, cosine and sine on, when no ally is out of its GCS's range:
    ``reward``, the enemies and allies left functional (the EMP's ``destroyed`` too), ``move_allies``
    (on the functional allies of x_t), the ground radars' headings, ``move_enemies`` (``vel``
    changed in place) and ``sensor_state`` of tick ``tick + 1``. ``flags`` are the sanitized
    radar, EMP, jammer, spoofer and hacker flags. Returns ``rewards, hit, out_of_link, f_e,
    emp_used, f_a, pos, vel, heading, eo, gcs_controlled, gr_heading, enemy_pos, in_area, any
    enemy functional`` and ``sensor_state``'s five."""
    n, ne, n_gr = ally_pos.shape[0], enemy_pos.shape[0], gr_pos.shape[0]
    rewards, hit, out = reward(ally_pos, enemy_pos, f_a, f_e, payload, flags[1], flags[2], flags[4], flags[3], immune,
                               e_linked, tanh_d, tanh_u, r_n, egcs_pos, r_egcs)
    fe2 = np.empty(ne, dtype=np.bool_)
    any_fe = False
    for j in range(ne):
        fe2[j] = f_e[j] and not hit[j] and not out[j]
        any_fe = any_fe or fe2[j]
    used2 = np.empty(n, dtype=np.bool_)
    fa2 = np.empty(n, dtype=np.bool_)
    for i in range(n):
        used2[i] = emp_used[i] or flags[1, i]
        fa2[i] = f_a[i]
    for q in range(destroyed.shape[0]):
        fa2[destroyed[q]] = False
    pos, vel_a, head2, eo2, linked = move_allies(ally_pos, heading, eo, f_a, speed_ratio, cos_ma, sin_ma, heading_rate,
                                                 eo_rate, v_max, v_as, v_eo, eo_max, dt, gcs_pos, r_gc)
    gr2 = np.empty(n_gr)
    for g in range(n_gr):
        gr2[g] = _wrap(gr_heading[g] + v_gr * gr_rate[g] * dt)
    epos, in_area = move_enemies(enemy_pos, vel, limit, speed, fe2, launch_tick, tick, dt, p_ra, r_ra)
    spos, shead, active, tpos, visible = sensor_state(gr_pos, gr2, pos, head2, eo2, fa2, flags[0], epos, fe2,
                                                      launch_tick, tick + 1)
    return (rewards, hit, out, fe2, used2, fa2, pos, vel_a, head2, eo2, linked, gr2, epos, in_area, any_fe, spos, shead,
            active, tpos, visible)


@_jit
def sensor_state(gr_pos, gr_heading, ally_pos, ally_heading, eo, functional, radar_on, enemy_pos, enemy_functional,
                 launch_tick, tick):
    """``World._sense``'s inputs of ``sense``: every sensor's position and wrapped heading (the
    ground radars, then each ally's radar, EO (heading + EO angle) and RF), which are active (a
    ground radar always; an ally's if it is functional, its radar also only when on), the
    targets' positions (allies, then enemies) and which are visible (functional allies, flying
    enemies), with the array code's operations in its order."""
    n_gr, n, ne = gr_pos.shape[0], ally_pos.shape[0], enemy_pos.shape[0]
    n_sensors = n_gr + 3 * n
    spos = np.empty((n_sensors, 2))
    shead = np.empty(n_sensors)
    active = np.ones(n_sensors, dtype=np.bool_)
    for g in range(n_gr):
        spos[g, 0], spos[g, 1] = gr_pos[g, 0], gr_pos[g, 1]
        shead[g] = gr_heading[g]
    for i in range(n):
        for s in range(3):
            r = n_gr + 3 * i + s
            spos[r, 0], spos[r, 1] = ally_pos[i, 0], ally_pos[i, 1]
            shead[r] = _wrap(ally_heading[i] + eo[i] if s == 1 else ally_heading[i])
            active[r] = functional[i] and (radar_on[i] if s == 0 else True)
    tpos = np.empty((n + ne, 2))
    visible = np.empty(n + ne, dtype=np.bool_)
    for i in range(n):
        tpos[i, 0], tpos[i, 1] = ally_pos[i, 0], ally_pos[i, 1]
        visible[i] = functional[i]
    for j in range(ne):
        tpos[n + j, 0], tpos[n + j, 1] = enemy_pos[j, 0], enemy_pos[j, 1]
        visible[n + j] = enemy_functional[j] and launch_tick[j] <= tick
    return spos, shead, active, tpos, visible


def compile_all() -> None:
    """Compile (or load from the cache) the kernels with the argument types the world uses."""
    f1, f2, b1 = np.zeros(2), np.zeros((2, 2)), np.ones(2, dtype=bool)
    b2 = np.ones((2, 2), dtype=bool)
    count_pairs(f2, f1, b1, f2, b1, b2)
    detect_pairs(f2, f1, f1, f1, f1, b1, f2, b1, b2, f1, f1)
    i1 = np.zeros(2, dtype=np.int64)
    apply_setpoints(i1, i1, i1, i1, f1, f1, f1, i1, i1, 4, f1, f1, f1, f1, 0.0)
    apply_commands(i1, i1, f1, i1, i1, f1, b1, np.zeros(2, dtype=np.uint8), 1, 30, -np.inf, np.inf)
    place(i1, i1, f1, f1, f1, f2, f2, 1.0, 1.0, i1, 2, 1.0, 1, i1, -1, 0, 1)
    d2 = track_distances(f2, f2, 1.0)
    reward(f2, f2, b1, b1, i1, b1, b1, b1, b1, b1, b1, d2, f1, 1.0, f2, 1.0)
    move_allies(f2, f1, f1, b1, f1, f1, f1, f1, f1, 1.0, 1.0, 1.0, 1.0, 1.0, f2, 1.0)
    move_enemies(f2, f2.copy(), True, f1, b1, i1, 1, 1.0, f1, 1.0)
    attacker(f2, f1, i1, b1, i1, 1, f2, b1, f1, 1.0, 1, 1.0, 1.0)
    sensor_state(f2, f1, f2, f1, f1, b1, b1, f2, b1, i1, 1)
    sanitize(f1, f1, f1, f1, b1, b1, b1, b1, b1, f1)  # the actions of the policies and of the wire
    sanitize(f1, f1, f1, f1, f1, f1, f1, f1, f1, f1)
    for flag in (b1, f1):  # World.step's one-pass path, with the same actions
        sr, ma, hr, eo, flags, gr, d2, u = step_actions(f1, f1, f1, f1, flag, flag, flag, flag, flag, f1, b1, f2, f2, 1.0)
    step_motion(f2, f2, b1, b1, i1, flags, b1, b1, d2, u, 1.0, f2, 1.0, b1, i1, f1, f1, sr, f1, f1, hr, eo, 1.0, 1.0, 1.0,
                1.0, 1.0, f2, 1.0, f2, f1, 1.0, gr, f2.copy(), True, f1, i1, 1, f1, 1.0)


if __name__ == "__main__":
    compile_all()
