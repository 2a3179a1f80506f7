"""Compiled command values on both sides of the wire (numba): ``sim_vehicles.protocol.units``'s passes.

The float operations are the readable forms' one for one (float32 rounding as a cast, numpy's
``clip`` as ``_clip``), so the two agree bit for bit, NaN, infinities and -0.0 included.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from sim_vehicles.protocol.records import E_RADAR_ON, MODE_GUIDED, ActionColumns, AutopilotCommands, CommandValues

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
def command_fields(actions, v_max_m_s, v_as_max_rad_s):
    """The wire's ``vn, ve, yaw_rate, eo_rate, flags, gr_rate`` of sanitized actions."""
    a = actions
    n = a.speed_ratio.shape[0]
    vn, ve, yaw, eo = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    flags = np.empty(n, dtype=np.uint8)
    for i in range(n):
        speed = a.speed_ratio[i] * v_max_m_s
        vn[i] = np.float64(np.float32(speed * a.sin_angle[i]))
        ve[i] = np.float64(np.float32(speed * a.cos_angle[i]))
        yaw[i] = np.float64(np.float32(-a.heading_rate[i] * v_as_max_rad_s))
        eo[i] = np.float64(np.float32(a.eo_rate[i]))
        f = 0
        if a.radar_on[i] > 0.5:
            f += 1
        if a.emp[i] > 0.5:
            f += 2
        if a.jam[i] > 0.5:
            f += 4
        if a.spoof[i] > 0.5:
            f += 8
        if a.hack[i] > 0.5:
            f += 16
        flags[i] = f
    gr = np.empty(a.gr_rate.shape[0])
    for g in range(a.gr_rate.shape[0]):
        gr[g] = np.float64(np.float32(a.gr_rate[g]))
    return vn, ve, yaw, eo, flags, gr


@_jit
def action_fields(wire, v_max_m_s, v_as_max_rad_s):
    """What the vehicles make of the wire's values: ``speed_ratio, heading_rate, eo_rate, flags (5, N), gr_rate``."""
    n = wire.vn_m_s.shape[0]
    sr, hr, eo = np.empty(n), np.empty(n), np.empty(n)
    out = np.empty((5, n), dtype=np.bool_)
    for i in range(n):
        sr[i] = _clip(math.hypot(wire.vn_m_s[i], wire.ve_m_s[i]) / v_max_m_s, 0.0, 1.0) if v_max_m_s > 0 else 0.0
        hr[i] = _clip(-wire.yaw_rate[i] / v_as_max_rad_s, -1.0, 1.0) if v_as_max_rad_s > 0 else 0.0
        eo[i] = _clip(wire.eo_rate[i], -1.0, 1.0)
        f = wire.flags[i]
        out[0, i] = (f & 1) > 0
        out[1, i] = (f & 2) > 0
        out[2, i] = (f & 4) > 0
        out[3, i] = (f & 8) > 0
        out[4, i] = (f & 16) > 0
    gr = np.empty(wire.gr_rate.shape[0])
    for g in range(wire.gr_rate.shape[0]):
        gr[g] = _clip(wire.gr_rate[g], -1.0, 1.0)
    return sr, hr, eo, out, gr


@_jit
def roundtrip_fields(actions, v_max_m_s, v_as_max_rad_s):
    """``command_fields`` then ``action_fields``: ``vn, ve`` and ``action_fields``' values."""
    vn, ve, yaw, eo, flags, gr = command_fields(actions, v_max_m_s, v_as_max_rad_s)
    sr, hr, eo2, fl, gr2 = action_fields(CommandValues(vn, ve, yaw, eo, flags, gr), v_max_m_s, v_as_max_rad_s)
    return vn, ve, sr, hr, eo2, fl, gr2


@_jit
def vehicle_fields(autopilots, tick, t_s, gr_rate, v_max_m_s, v_as_max_rad_s):
    """The autopilots' wire values (fresh setpoints, this tick's effector bits), then ``action_fields``."""
    a = autopilots
    n = a.cmd_tick.shape[0]
    vn, ve, yaw = np.empty(n), np.empty(n), np.empty(n)
    flags = np.empty(n, dtype=np.uint8)
    for i in range(n):
        f = np.uint8(a.fire[i]) if a.cmd_tick[i] == tick else np.uint8(0)
        flags[i] = f | (np.uint8(a.radar_on[i]) * np.uint8(E_RADAR_ON))
        fresh = a.mode[i] == MODE_GUIDED and t_s - a.setpoint_time_s[i] <= a.timeout_s[i]
        vn[i] = a.setpoint_vn_m_s[i] if fresh else 0.0
        ve[i] = a.setpoint_ve_m_s[i] if fresh else 0.0
        yaw[i] = a.setpoint_yaw_rate[i] if fresh else 0.0
    sr, hr, eo, fl, gr = action_fields(CommandValues(vn, ve, yaw, a.eo_rate, flags, gr_rate), v_max_m_s, v_as_max_rad_s)
    return vn, ve, sr, hr, eo, fl, gr


# -- entries: the NamedTuple arguments as plain tuples (``kernels.__init__``'s wrappers), rebuilt here -------


@_jit
def enter_command_fields(actions, v_max_m_s, v_as_max_rad_s):
    return command_fields(ActionColumns(*actions), v_max_m_s, v_as_max_rad_s)


@_jit
def enter_action_fields(wire, v_max_m_s, v_as_max_rad_s):
    return action_fields(CommandValues(*wire), v_max_m_s, v_as_max_rad_s)


@_jit
def enter_roundtrip_fields(actions, v_max_m_s, v_as_max_rad_s):
    return roundtrip_fields(ActionColumns(*actions), v_max_m_s, v_as_max_rad_s)


@_jit
def enter_vehicle_fields(autopilots, tick, t_s, gr_rate, v_max_m_s, v_as_max_rad_s):
    return vehicle_fields(AutopilotCommands(*autopilots), tick, t_s, gr_rate, v_max_m_s, v_as_max_rad_s)
