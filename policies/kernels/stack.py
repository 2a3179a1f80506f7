"""The decision stack's per-tick pass, compiled: ``policies.stack.stack_front`` and ``stack_back``
and their parts (the supervision, the targets, the observation, the station keeping, the drone
rules), and the actor's forward pass for acting (``policies.drone.actor_command``).

Each function here is the compiled twin of the readable function of the same name in the module
that owns the model (``policies.stack``, ``policies.supervision``, ``policies.drone``); the
readable one is the reference (its docstring has the math), the tests hold this one to it. The
same arithmetic in the same order (no ``fastmath``), so the same numbers, with the exceptions the
package's docstring lists (libm's angles; ``actor_command``'s fused multiply-adds).

A twin that takes or gives NamedTuples is a Python function that enters its loop (``_NAME``) with
plain tuples, which the loop names back (``DroneRows(*drones)``; a loop called from another one
takes the NamedTuples themselves), and names the plain tuple the loop gives (``Fire._make``):
numba types a plain tuple of arrays in its C dispatcher, a NamedTuple in Python, field by field,
at every call. The field order is thus part of the compiled code: ``LAYOUT`` is checked at import.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from policies.drone import DroneRows, Engagement, Fire, Pointing, RuleKnobs, StationKnobs
from policies.stack import Back, Choices, Front, StackKnobs, Targets
from policies.supervision import MotionLayers
from policies.tracks import TrackRows
from sim_vehicles.kernels.layout import check

TYPES = (
    DroneRows,
    RuleKnobs,
    StationKnobs,
    Engagement,
    Fire,
    Pointing,
    TrackRows,
    MotionLayers,
    Choices,
    StackKnobs,
    Targets,
    Front,
    Back,
)
LAYOUT = 0xA204D099  # layout(TYPES) the loops below were written (and cached) for
check(__name__, TYPES, LAYOUT)

_jit = njit(cache=True, error_model="numpy")
TWO_PI = 2 * math.pi
_OPERATOR, _EXPERT, _AI, _NONE = 3, 2, 1, 0  # policies.supervision.Source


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
def _wrap(x):
    """``geometry.wrap_angle``: numpy's float remainder is Python's (fmod, then the divisor's sign)."""
    return (x + math.pi) % TWO_PI - math.pi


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
def observe_rows(rel_m, vel_m_s, with_vel):
    """``policies.drone.observe_rows``, compiled."""
    m = rel_m.shape[0]
    out = np.zeros((m, 7 if with_vel else 5), dtype=np.float32)
    scales = np.empty((3, m))
    for q in range(m):
        x, y = rel_m[q, 0], rel_m[q, 1]
        d = math.sqrt(x * x + y * y)
        s = _maximum(d, 1e-6)
        out[q, 0] = np.float32(x / s)
        out[q, 1] = np.float32(y / s)
        scales[0, q] = d / 10.0
        scales[1, q] = d / 100.0
        scales[2, q] = d / 1000.0
        if with_vel:
            out[q, 5] = np.float32(vel_m_s[q, 0] / 10.0)
            out[q, 6] = np.float32(vel_m_s[q, 1] / 10.0)
    return out, scales


def station_rows(ally_pos_m: np.ndarray, station: StationKnobs) -> tuple[np.ndarray, np.ndarray]:
    """``policies.drone.station_rows``, compiled."""
    return _station_rows(ally_pos_m, tuple(station))


@_jit
def _station_rows(ally_pos_m, station):
    station = StationKnobs(*station)
    n = ally_pos_m.shape[0]
    to = np.empty((n, 2))
    ratio = np.empty(n)
    half, step = station.radius_m * 0.5, station.v_max_m_s * station.dt_s
    for i in range(n):
        to[i, 0] = station.station_m[0] - ally_pos_m[i, 0]
        to[i, 1] = station.station_m[1] - ally_pos_m[i, 1]
        d = math.sqrt(to[i, 0] * to[i, 0] + to[i, 1] * to[i, 1])
        ratio[i] = _clip((d - half) / step, 0.0, 1.0) if d > station.radius_m else 0.0
    return to, ratio


def rules_fire(
    drones: DroneRows,
    target_row: np.ndarray,
    emp_allowed: np.ndarray,
    tracks: TrackRows,
    engagement: Engagement,
    rules: RuleKnobs,
) -> Fire:
    """``policies.drone.rules_fire``, compiled."""
    fire = _rules_fire(tuple(drones), target_row, emp_allowed, tuple(tracks), tuple(engagement), tuple(rules))
    return Fire._make(fire)


@_jit
def _rules_fire(drones, target_row, emp_allowed, tracks, engagement, rules):
    drones, tracks = DroneRows(*drones), TrackRows(*tracks)
    engagement, rules = Engagement(*engagement), RuleKnobs(*rules)
    n = target_row.shape[0]
    k = tracks.ids.shape[0]
    ticks, engaged_id = engagement.ticks, engagement.track_id
    rel = np.zeros((n, 2))
    has = np.zeros(n, dtype=np.bool_)
    emp = np.zeros(n, dtype=np.bool_)
    link = np.zeros(n, dtype=np.bool_)
    spoof = np.zeros(n, dtype=np.bool_)
    for i in range(n):
        h = target_row[i] >= 0 and drones.ok[i]  # without tracks: a target row, at distance 0
        has[i] = h
        d, m, tid, rf = 0.0, 0.0, -1, False
        if h and k > 0:
            r = target_row[i]
            rel[i, 0] = tracks.pos_m[r, 0] - drones.pos_m[i, 0]
            rel[i, 1] = tracks.pos_m[r, 1] - drones.pos_m[i, 1]
            d = math.sqrt(rel[i, 0] * rel[i, 0] + rel[i, 1] * rel[i, 1])
            m = rules.fire_sigmas * tracks.pos_std_m[r]
            m = m if (m < rules.fire_margin_max_m or m != m) else rules.fire_margin_max_m  # np.minimum
            tid = tracks.ids[r]
            rf = tracks.gcs_controlled[r]
        in_range = h and d <= rules.fire_range_m + m
        sure = h and d <= rules.fire_range_m
        if in_range:
            ticks[i] = ticks[i] + 1 if tid == engaged_id[i] else 1
            engaged_id[i] = tid
        else:
            ticks[i] = 0
            engaged_id[i] = -1
        escalated = ticks[i] > rules.escalate_ticks
        link[i] = in_range and (rf or escalated)
        spoof[i] = in_range and ((not rf) or escalated)
        emp[i] = sure and ticks[i] > rules.emp_ticks and emp_allowed[i]
    return rel, has, emp, link, spoof


def rules_point(bearing_rad: np.ndarray, drones: DroneRows, has: np.ndarray, rules: RuleKnobs) -> Pointing:
    """``policies.drone.rules_point``, compiled."""
    return Pointing._make(_rules_point(bearing_rad, tuple(drones), has, tuple(rules)))


@_jit
def _rules_point(bearing_rad, drones, has, rules):
    drones, rules = DroneRows(*drones), RuleKnobs(*rules)
    n = bearing_rad.shape[0]
    heading_rate = np.empty(n)
    eo_rate = np.empty(n)
    turn = rules.turn_per_tick_rad
    turn_scale = max(turn, 1e-9)
    eo_scale = max(rules.eo_turn_per_tick_rad, 1e-9)
    eo_max = rules.eo_max_rad
    for i in range(n):
        hr = _clip(_wrap(bearing_rad[i] - drones.heading_rad[i]) / turn_scale, -1.0, 1.0) if has[i] else 1.0
        heading_rate[i] = hr
        new_heading = drones.heading_rad[i] + turn * hr
        want = _clip(_wrap(bearing_rad[i] - new_heading), -eo_max, eo_max) if has[i] else 0.0
        eo_rate[i] = _clip((want - drones.eo_rad[i]) / eo_scale, -1.0, 1.0)
    return heading_rate, eo_rate


@_jit
def supervised_assignment(ai_row, operator_target_id, track_ids):
    """``policies.supervision.supervised_assignment``, compiled."""
    n, k = ai_row.shape[0], track_ids.shape[0]
    rows = np.empty(n, dtype=np.int64)
    source = np.empty(n, dtype=np.int8)
    any_order = False
    for i in range(n):
        if operator_target_id[i] >= 0:
            any_order = True
    for i in range(n):
        r = -1
        if any_order:  # the first track whose id the order names
            for j in range(k):
                if track_ids[j] == operator_target_id[i]:
                    r = j
                    break
        if r >= 0:
            rows[i], source[i] = r, _OPERATOR
        else:
            rows[i] = ai_row[i]
            source[i] = _AI if ai_row[i] >= 0 else _NONE
    return rows, source


def supervised_motion(layers: MotionLayers) -> tuple[np.ndarray, np.ndarray]:
    """``policies.supervision.supervised_motion``, compiled."""
    return _supervised_motion(tuple(layers))


@_jit
def _supervised_motion(layers):
    layers = MotionLayers(*layers)
    n = layers.ai.shape[0]
    values = np.empty((n, 2))
    source = np.empty(n, dtype=np.int8)
    for i in range(n):
        if layers.operator_on[i]:
            a, b, s = layers.operator[i, 0], layers.operator[i, 1], _OPERATOR
        elif layers.expert_on[i]:
            a, b, s = layers.expert[i, 0], layers.expert[i, 1], _EXPERT
        else:
            a, b, s = layers.ai[i, 0], layers.ai[i, 1], _AI if layers.ai_on[i] else _NONE
        values[i, 0], values[i, 1], source[i] = a, b, s
    return values, source


def target_rows(ok: np.ndarray, rows: np.ndarray, tracks: TrackRows, ally_pos_m: np.ndarray) -> Targets:
    """``policies.stack.target_rows``, compiled."""
    return Targets._make(_target_rows(ok, rows, tuple(tracks), ally_pos_m))


@_jit
def _target_rows(ok, rows, tracks, ally_pos_m):
    tracks = TrackRows(*tracks)
    n, k = ok.shape[0], tracks.ids.shape[0]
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
                rel[i, 0], rel[i, 1] = tracks.pos_m[r, 0] - ally_pos_m[i, 0], tracks.pos_m[r, 1] - ally_pos_m[i, 1]
                vel[i, 0], vel[i, 1] = tracks.vel_m_s[r, 0], tracks.vel_m_s[r, 1]
                target_id[i] = tracks.ids[r]
    pursuers = np.empty(m, dtype=np.int64)
    rel_p, vel_p = np.empty((m, 2)), np.empty((m, 2))
    q = 0
    for i in range(n):
        if has[i]:
            pursuers[q] = i
            rel_p[q, 0], rel_p[q, 1], vel_p[q, 0], vel_p[q, 1] = rel[i, 0], rel[i, 1], vel[i, 0], vel[i, 1]
            q += 1
    return has, rel, vel, target_id, pursuers, rel_p, vel_p


def stack_front(
    drones: DroneRows, choices: Choices, tracks: TrackRows, engagement: Engagement, knobs: StackKnobs
) -> Front:
    """``policies.stack.stack_front``, compiled. The angles are libm's ``atan2``, which gives
    numpy's ``arctan2`` bits where numpy has no SIMD version of it (x86-64 up to AVX2;
    tests/policies/test_stack.py checks it)."""
    plain_knobs = (tuple(knobs.rules), tuple(knobs.station), knobs.obs_velocity)
    (
        rows,
        assign_source,
        targets,
        obs_rows,
        scales,
        station_motion,
        expert_on,
        expert_drones,
        fire,
        fired,
        fired_ids,
        pointing,
    ) = _stack_front(tuple(drones), tuple(choices), tuple(tracks), tuple(engagement), plain_knobs)
    return Front(
        rows,
        assign_source,
        Targets._make(targets),
        obs_rows,
        scales,
        station_motion,
        expert_on,
        expert_drones,
        Fire._make(fire),
        fired,
        fired_ids,
        Pointing._make(pointing),
    )


@_jit
def _stack_front(drones, choices, tracks, engagement, knobs):
    drones, choices = DroneRows(*drones), Choices(*choices)
    tracks, engagement = TrackRows(*tracks), Engagement(*engagement)
    rules, station, obs_velocity = RuleKnobs(*knobs[0]), StationKnobs(*knobs[1]), knobs[2]
    n = drones.ok.shape[0]
    rows, assign_source = supervised_assignment(choices.ai_row, choices.operator_target_id, tracks.ids)
    found = _target_rows(drones.ok, rows, tracks, drones.pos_m)
    targets = Targets(*found)
    obs_rows, scales = observe_rows(targets.pursuer_rel_m, targets.pursuer_vel_m_s, obs_velocity)
    to, ratio = _station_rows(drones.pos_m, station)
    station_motion = np.empty((n, 2))
    expert_on = np.empty(n, dtype=np.bool_)
    for i in range(n):
        station_motion[i, 0] = ratio[i]
        station_motion[i, 1] = math.atan2(to[i, 1], to[i, 0])
        expert_on[i] = choices.expert_on[i] and targets.has[i]
    fired_at = _rules_fire(drones, rows, np.ones(n, dtype=np.bool_), tracks, engagement, rules)
    fire = Fire(*fired_at)
    bearing = np.empty(n)
    fired = np.empty(n, dtype=np.bool_)
    for i in range(n):
        bearing[i] = math.atan2(fire.rel_m[i, 1], fire.rel_m[i, 0])
        fired[i] = fire.emp[i] or fire.link[i] or fire.spoof[i]
    pointing = _rules_point(bearing, drones, fire.has, rules)
    return (
        rows,
        assign_source,
        found,
        obs_rows,
        scales,
        station_motion,
        expert_on,
        _rows_of(expert_on),
        fired_at,
        fired,
        targets.target_id[_rows_of(fired)],
        pointing,
    )


def stack_back(
    layers: MotionLayers,
    pursuers: np.ndarray,
    ai_command: np.ndarray,
    noise: np.ndarray,
    functional: np.ndarray,
    obs_rows: np.ndarray,
) -> Back:
    """``policies.stack.stack_back``, compiled. The action rows' ``cos`` and ``sin`` are libm's,
    which give numpy's bits where numpy has no SIMD version of them."""
    return Back._make(_stack_back(tuple(layers), pursuers, ai_command, noise, functional, obs_rows))


@_jit
def _stack_back(layers, pursuers, ai_command, noise, functional, obs_rows):
    layers = MotionLayers(*layers)
    with_noise = noise.shape[0] > 0
    for q in range(pursuers.shape[0]):
        d = pursuers[q]
        for c in range(2):
            layers.ai[d, c] = ai_command[q, c] + noise[d, c] if with_noise else ai_command[q, c]
    motion, source = _supervised_motion(layers)
    n = motion.shape[0]
    speed = np.empty(n)
    angle = np.empty(n)
    action = np.empty((n, 3), dtype=np.float32)
    for i in range(n):
        a = _clip(motion[i, 0], 0.0, 1.0)
        b = _wrap(motion[i, 1])
        if not functional[i]:
            a, b = 0.0, 0.0
        motion[i, 0], motion[i, 1] = a, b
        speed[i], angle[i] = a, b
        action[i, 0] = np.float32(_clip(a, 0.0, 1.0))
        action[i, 1] = np.float32(math.cos(b))
        action[i, 2] = np.float32(math.sin(b))
    obs = np.zeros((n, obs_rows.shape[1]), dtype=np.float32)
    for q in range(pursuers.shape[0]):
        for c in range(obs_rows.shape[1]):
            obs[pursuers[q], c] = obs_rows[q, c]
    return motion, source, speed, angle, action, obs


@njit(cache=True, error_model="numpy", fastmath={"contract"})
def actor_command(obs, flat, sizes):
    """``policies.drone.actor_command``, compiled. In float32 as torch computes, with fused
    multiply-adds in the layers' sums (``contract``: the hidden layers of a batch give torch's
    bits here, the small output layer and single rows may differ in the last bit, as torch's own
    kernels differ between CPUs)."""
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
