"""The compiled tick of the world: the scene, the reward, the actions' domain, the drones' motion,
the attacker's command and ``World.step``'s two passes (the references: ``sensors.sensor_state``,
``reward``, ``motion``, ``attacker``, ``onepass``).

One file, because ``step_motion`` fuses the others' loops and numba's cache keys on a loop's own
file: a loop it calls from another file could change under it unseen.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from sim_vehicles.attacker import GOLDEN_RAD, ROLE_DECOY, WEAVE_FADE_M, AttackPlan
from sim_vehicles.kernels.layout import check
from sim_vehicles.motion import AllyMotion, EnemyMotion
from sim_vehicles.onepass import ActionTerms, StepMotion
from sim_vehicles.reward import Reward
from sim_vehicles.sensors import SensorState
from sim_vehicles.state import Actions, Allies, Enemies, GroundRadars, ModelParams, TickInputs

_jit = njit(cache=True, error_model="numpy")
_named = tuple.__new__  # a NamedTuple of values in its field order, without its Python-level __new__ (~0.4 us)
TWO_PI = 2.0 * math.pi

TYPES = (
    Allies,
    Enemies,
    GroundRadars,
    Actions,
    TickInputs,
    ModelParams,
    SensorState,
    Reward,
    AllyMotion,
    EnemyMotion,
    AttackPlan,
    ActionTerms,
    StepMotion,
)
LAYOUT = 0x75EE0445  # layout(TYPES) the loops below were written (and cached) for
check(__name__, TYPES, LAYOUT)


@_jit
def _wrap(x):
    return (x + math.pi) % TWO_PI - math.pi


# -- the scene (sensors) ----------------------------------------------------------------------


@_jit
def _sensor_state(radars, allies, enemies, tick):
    radars, allies, enemies = GroundRadars(*radars), Allies(*allies), Enemies(*enemies)
    n_gr, n, ne = radars.pos_m.shape[0], allies.pos_m.shape[0], enemies.pos_m.shape[0]
    n_sensors = n_gr + 3 * n
    spos = np.empty((n_sensors, 2))
    shead = np.empty(n_sensors)
    active = np.ones(n_sensors, dtype=np.bool_)
    for g in range(n_gr):
        spos[g, 0], spos[g, 1] = radars.pos_m[g, 0], radars.pos_m[g, 1]
        shead[g] = radars.heading_rad[g]
    for i in range(n):
        for s in range(3):
            r = n_gr + 3 * i + s
            spos[r, 0], spos[r, 1] = allies.pos_m[i, 0], allies.pos_m[i, 1]
            shead[r] = _wrap(allies.heading_rad[i] + allies.eo_rad[i] if s == 1 else allies.heading_rad[i])
            active[r] = allies.functional[i] and (allies.radar_on[i] if s == 0 else True)
    tpos = np.empty((n + ne, 2))
    visible = np.empty(n + ne, dtype=np.bool_)
    for i in range(n):
        tpos[i, 0], tpos[i, 1] = allies.pos_m[i, 0], allies.pos_m[i, 1]
        visible[i] = allies.functional[i]
    for j in range(ne):
        tpos[n + j, 0], tpos[n + j, 1] = enemies.pos_m[j, 0], enemies.pos_m[j, 1]
        visible[n + j] = enemies.functional[j] and enemies.launch_tick[j] <= tick
    return spos, shead, active, tpos, visible


def sensor_state(radars: GroundRadars, allies: Allies, enemies: Enemies, tick: int) -> SensorState:
    return _named(SensorState, _sensor_state(tuple(radars), tuple(allies), tuple(enemies), tick))


# -- reward ------------------------------------------------------------------------------------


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
def track_distances(ally_pos_m, enemy_pos_m, tanh_scale_m):
    """Compiled ``reward.track_distances`` (arrays: no tuples to unpack)."""
    n, ne = ally_pos_m.shape[0], enemy_pos_m.shape[0]
    out = np.empty((n, ne))
    for i in range(n):
        for j in range(ne):
            out[i, j] = (
                abs(ally_pos_m[i, 0] - enemy_pos_m[j, 0]) + abs(ally_pos_m[i, 1] - enemy_pos_m[j, 1])
            ) / tanh_scale_m
    return out


@_jit
def _reward(allies, enemies, actions, inputs, params):
    allies, enemies, actions = Allies(*allies), Enemies(*enemies), Actions(*actions)
    inputs, params = TickInputs(*inputs), ModelParams(*params)
    f_a, f_e = allies.functional, enemies.functional
    n, ne = allies.pos_m.shape[0], enemies.pos_m.shape[0]
    rewards = np.empty(n)
    hit = np.zeros(ne, dtype=np.bool_)
    row = np.empty(ne)
    for i in range(n):
        neut = 0
        for j in range(ne):
            w = enemies.payload[j] if f_a[i] and f_e[j] else 0
            row[j] = w * inputs.tanh_track[i, j]
            eff = (
                actions.emp[i]
                or (actions.spoof[i] and not enemies.spoof_immune[j])
                or ((actions.jam[i] or actions.hack[i]) and enemies.gcs_controlled[j])
            )
            if eff and f_a[i]:
                if (
                    math.hypot(allies.pos_m[i, 0] - enemies.pos_m[j, 0], allies.pos_m[i, 1] - enemies.pos_m[j, 1])
                    <= params.r_n_m
                ):
                    neut += w
                    hit[j] = True
        r_track = -(0.0 + _pairwise_sum(row, 0, ne))
        r_track -= (1.0 if f_a[i] else 0.0) * inputs.tanh_control[i]
        rewards[i] = r_track + neut
    out = np.empty(ne, dtype=np.bool_)
    for j in range(ne):
        hit[j] = hit[j] and f_e[j]
        out[j] = (
            enemies.gcs_controlled[j]
            and f_e[j]
            and (
                math.hypot(enemies.pos_m[j, 0] - enemies.gcs_pos_m[j, 0], enemies.pos_m[j, 1] - enemies.gcs_pos_m[j, 1])
                > params.r_egcs_m
            )
        )
    return rewards, hit, out


def reward(allies: Allies, enemies: Enemies, actions: Actions, inputs: TickInputs, params: ModelParams) -> Reward:
    return _named(Reward, _reward(tuple(allies), tuple(enemies), tuple(actions), tuple(inputs), tuple(params)))


# -- motion ------------------------------------------------------------------------------------


@_jit
def _rate(x):
    """np.clip(x, -1, 1) with NaN read as 0."""
    v = float(x)
    if v < -1.0:
        v = -1.0
    elif v > 1.0:
        v = 1.0
    return 0.0 if v != v else v


@_jit
def _sanitize(actions):
    """``motion.sanitize`` as numpy computes it (np.clip keeps a zero's sign; np.maximum(-0.0, 0.0)
    is +0.0); the flags are the rows of one (5, N) array."""
    actions = Actions(*actions)
    n = actions.speed_ratio.shape[0]
    sr, ma, hr, eo = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    flags = np.empty((5, n), dtype=np.bool_)
    for i in range(n):
        v = _rate(actions.speed_ratio[i])
        sr[i] = v if v > 0.0 else 0.0
        hr[i] = _rate(actions.heading_rate[i])
        eo[i] = _rate(actions.eo_rate[i])
        a = _wrap(float(actions.move_angle_rad[i]))
        ma[i] = 0.0 if a != a else a
        flags[0, i] = actions.radar_on[i] > 0.5
        flags[1, i] = actions.emp[i] > 0.5
        flags[2, i] = actions.jam[i] > 0.5
        flags[3, i] = actions.spoof[i] > 0.5
        flags[4, i] = actions.hack[i] > 0.5
    gr = np.empty(actions.gr_rate.shape[0])
    for g in range(actions.gr_rate.shape[0]):
        gr[g] = _rate(actions.gr_rate[g])
    return sr, ma, hr, eo, flags, gr


def _actions(sr, ma, hr, eo, flags, gr) -> Actions:
    """``Actions`` with the flags as the rows of one array (numba boxes an array ~1 us a piece)."""
    return _named(Actions, (sr, ma, hr, eo, flags[0], flags[1], flags[2], flags[3], flags[4], gr))


def sanitize(actions: Actions) -> Actions:
    return _actions(*_sanitize(tuple(actions)))


@_jit
def _move_allies(allies, actions, inputs, params):
    allies, actions, inputs, params = Allies(*allies), Actions(*actions), TickInputs(*inputs), ModelParams(*params)
    n = allies.pos_m.shape[0]
    dt = params.dt_s
    pos = np.empty((n, 2))
    vel = np.empty((n, 2))
    heading = np.empty(n)
    eo = np.empty(n)
    linked = np.empty(n, dtype=np.bool_)
    for i in range(n):
        f = 1.0 if allies.functional[i] else 0.0
        speed = params.v_sr_max_m_s * actions.speed_ratio[i] * f
        vel[i, 0] = inputs.cos_move[i] * speed
        vel[i, 1] = inputs.sin_move[i] * speed
        pos[i, 0] = allies.pos_m[i, 0] + vel[i, 0] * dt
        pos[i, 1] = allies.pos_m[i, 1] + vel[i, 1] * dt
        heading[i] = _wrap(allies.heading_rad[i] + params.v_as_max_rad_s * actions.heading_rate[i] * dt * f)
        e = allies.eo_rad[i] + params.v_eo_max_rad_s * actions.eo_rate[i] * dt * f
        eo[i] = min(max(e, -params.eo_max_rad), params.eo_max_rad)
        linked[i] = math.hypot(pos[i, 0] - allies.gcs_pos_m[i, 0], pos[i, 1] - allies.gcs_pos_m[i, 1]) <= params.r_gc_m
    return pos, vel, heading, eo, linked


def move_allies(allies: Allies, actions: Actions, inputs: TickInputs, params: ModelParams) -> AllyMotion:
    return _named(AllyMotion, _move_allies(tuple(allies), tuple(actions), tuple(inputs), tuple(params)))


@_jit
def _move_enemies(enemies, inputs, params):
    enemies, inputs, params = Enemies(*enemies), TickInputs(*inputs), ModelParams(*params)
    ne = enemies.pos_m.shape[0]
    vel, p_ra = inputs.enemy_vel_m_s, params.p_ra_m
    pos = np.empty((ne, 2))
    in_area = False
    for j in range(ne):
        vx, vy = vel[j, 0], vel[j, 1]
        if inputs.enemy_limited:
            if vx != vx:
                vx = 0.0
            if vy != vy:
                vy = 0.0
            norm = math.hypot(vx, vy)
            k = min(norm, enemies.speed_m_s[j]) / max(norm, 1e-12)
            vx *= k
            vy *= k
        if not (enemies.functional[j] and enemies.launch_tick[j] <= inputs.tick):
            vx = vy = 0.0
        vel[j, 0], vel[j, 1] = vx, vy
        pos[j, 0] = enemies.pos_m[j, 0] + vx * params.dt_s
        pos[j, 1] = enemies.pos_m[j, 1] + vy * params.dt_s
        if enemies.functional[j] and math.hypot(pos[j, 0] - p_ra[0], pos[j, 1] - p_ra[1]) <= params.r_ra_m:
            in_area = True
    return pos, in_area


def move_enemies(enemies: Enemies, inputs: TickInputs, params: ModelParams) -> EnemyMotion:
    return _named(EnemyMotion, _move_enemies(tuple(enemies), tuple(inputs), tuple(params)))


# -- the attacker ------------------------------------------------------------------------------


@_jit
def _attacker(enemies, allies, tick, plan):
    enemies, allies, plan = Enemies(*enemies), Allies(*allies), AttackPlan(*plan)
    ne, n = enemies.pos_m.shape[0], allies.pos_m.shape[0]
    pos, speed, p_ra, dt = enemies.pos_m, enemies.speed_m_s, plan.p_ra_m, plan.dt_s
    vel = np.empty((ne, 2))
    for j in range(ne):
        tx, ty = p_ra[0] - pos[j, 0], p_ra[1] - pos[j, 1]
        dist = math.hypot(tx, ty)
        m = max(dist, 1e-9)
        step = min(speed[j], dist / dt)
        vel[j, 0] = tx / m * step
        vel[j, 1] = ty / m * step
        if plan.weave_rad > 0.0:
            off = plan.weave_rad * min(1.0, dist / WEAVE_FADE_M)
            off = off * math.sin(2.0 * math.pi * tick / plan.weave_period_ticks + j * GOLDEN_RAD)
            c, s = math.cos(off), math.sin(off)
            vx, vy = vel[j, 0], vel[j, 1]
            vel[j, 0] = c * vx - s * vy
            vel[j, 1] = s * vx + c * vy
        if enemies.role[j] == ROLE_DECOY:
            gx = p_ra[0] + -tx / m * plan.standoff_m - pos[j, 0]
            gy = p_ra[1] + -ty / m * plan.standoff_m - pos[j, 1]
            gd = math.hypot(gx, gy)
            g = max(gd, 1e-9)
            s = min(speed[j], gd / dt)
            vel[j, 0] = gx / g * s
            vel[j, 1] = gy / g * s
            best = -1
            near = 0.0
            for i in range(n):  # the first nearest functional ally, as np.argmin picks it
                if allies.functional[i]:
                    d = math.hypot(pos[j, 0] - allies.pos_m[i, 0], pos[j, 1] - allies.pos_m[i, 1])
                    if best < 0 or d < near:
                        best, near = i, d
            if best >= 0 and near < plan.evade_range_m:
                k = max(near, 1e-9)
                vel[j, 0] = (pos[j, 0] - allies.pos_m[best, 0]) / k * speed[j]
                vel[j, 1] = (pos[j, 1] - allies.pos_m[best, 1]) / k * speed[j]
        if not (enemies.functional[j] and enemies.launch_tick[j] <= tick):
            vel[j, 0] = vel[j, 1] = 0.0
    return vel


def attacker(enemies: Enemies, allies: Allies, tick: int, plan: AttackPlan) -> np.ndarray:
    return _attacker(tuple(enemies), tuple(allies), tick, tuple(plan))


# -- the tick in two passes (onepass) ----------------------------------------------------------


@_jit
def _indices(mask):
    """np.flatnonzero(mask)."""
    k = 0
    for j in range(mask.shape[0]):
        k += 1 if mask[j] else 0
    out = np.empty(k, dtype=np.int64)
    k = 0
    for j in range(mask.shape[0]):
        if mask[j]:
            out[k] = j
            k += 1
    return out


@_jit
def _step_actions(actions, allies, enemies, tick, plan, params):
    allies, enemies, params = Allies(*allies), Enemies(*enemies), ModelParams(*params)
    command = _attacker(enemies, allies, tick, plan)
    sr, ma, hr, eo, flags, gr = _sanitize(actions)
    n = sr.shape[0]
    u = np.empty(n)
    for i in range(n):
        flags[1, i] = flags[1, i] and allies.functional[i]  # the EMP of the functional allies
        u[i] = abs(ma[i]) + abs(sr[i])
    track_arg = track_distances(allies.pos_m, enemies.pos_m, params.tanh_scale_m)
    return command, sr, ma, hr, eo, flags, gr, track_arg, u, _indices(flags[1])


def step_actions(
    actions: Actions, allies: Allies, enemies: Enemies, tick: int, plan: AttackPlan, params: ModelParams
) -> ActionTerms:
    command, sr, ma, hr, eo, flags, gr, track_arg, control_arg, emp_fired = _step_actions(
        tuple(actions), tuple(allies), tuple(enemies), tick, tuple(plan), tuple(params)
    )
    return _named(ActionTerms, (command, _actions(sr, ma, hr, eo, flags, gr), track_arg, control_arg, emp_fired))


@_jit
def _step_motion(allies, enemies, radars, actions, inputs, params):
    allies, enemies, radars, actions = Allies(*allies), Enemies(*enemies), GroundRadars(*radars), Actions(*actions)
    inputs, params = TickInputs(*inputs), ModelParams(*params)
    n, ne, n_gr = allies.pos_m.shape[0], enemies.pos_m.shape[0], radars.pos_m.shape[0]
    rewards, hit, out = _reward(allies, enemies, actions, inputs, params)
    enemy_functional = np.empty(ne, dtype=np.bool_)
    any_enemy = False
    for j in range(ne):
        enemy_functional[j] = enemies.functional[j] and not hit[j] and not out[j]
        any_enemy = any_enemy or enemy_functional[j]
    emp_used = np.empty(n, dtype=np.bool_)
    ally_functional = np.empty(n, dtype=np.bool_)
    for i in range(n):
        emp_used[i] = allies.emp_used[i] or actions.emp[i]
        ally_functional[i] = allies.functional[i]
    for q in range(inputs.destroyed.shape[0]):
        ally_functional[inputs.destroyed[q]] = False
    pos, vel, heading, eo, linked = _move_allies(allies, actions, inputs, params)
    gr_heading = np.empty(n_gr)
    for g in range(n_gr):
        gr_heading[g] = _wrap(radars.heading_rad[g] + params.v_gr_max_rad_s * actions.gr_rate[g] * params.dt_s)
    enemies = Enemies(
        enemies.pos_m,
        enemies.payload,
        enemies.gcs_controlled,
        enemies.gcs_pos_m,
        enemy_functional,
        enemies.speed_m_s,
        enemies.launch_tick,
        enemies.role,
        enemies.spoof_immune,
    )
    enemy_pos, in_area = _move_enemies(enemies, inputs, params)
    allies = Allies(pos, heading, eo, ally_functional, allies.gcs_pos_m, actions.radar_on, emp_used)
    enemies = Enemies(
        enemy_pos,
        enemies.payload,
        enemies.gcs_controlled,
        enemies.gcs_pos_m,
        enemy_functional,
        enemies.speed_m_s,
        enemies.launch_tick,
        enemies.role,
        enemies.spoof_immune,
    )
    scene = _sensor_state(GroundRadars(radars.pos_m, gr_heading), allies, enemies, inputs.tick + 1)
    return (
        0.0 + _pairwise_sum(rewards, 0, n),
        rewards,
        _indices(hit),
        _indices(out),
        enemy_functional,
        any_enemy,
        enemy_pos,
        in_area,
        ally_functional,
        emp_used,
        pos,
        vel,
        heading,
        eo,
        linked,
        gr_heading,
        scene,
    )


def step_motion(
    allies: Allies, enemies: Enemies, radars: GroundRadars, actions: Actions, inputs: TickInputs, params: ModelParams
) -> StepMotion:
    out = _step_motion(tuple(allies), tuple(enemies), tuple(radars), tuple(actions), tuple(inputs), tuple(params))
    return _named(StepMotion, (*out[:-1], _named(SensorState, out[-1])))
