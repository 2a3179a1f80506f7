"""The compiled bulk intake of the autopilots: ``apply_setpoints``, ``apply_commands`` (the
references are in ``sim_vehicles.intake``)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from sim_vehicles.intake import (
    NOT_FINITE,
    UNSUPPORTED,
    CommandRows,
    CommandRule,
    CommandTargets,
    SetpointRows,
    Setpoints,
)
from sim_vehicles.kernels.layout import check

_jit = njit(cache=True, error_model="numpy")

TYPES = (SetpointRows, Setpoints, CommandRows, CommandTargets, CommandRule)
LAYOUT = 0x296AD538  # layout(TYPES) the loops below were written (and cached) for
check(__name__, TYPES, LAYOUT)


@_jit
def _apply_setpoints(rows, setpoints, guided_mode, t_s):
    rows, setpoints = SetpointRows(*rows), Setpoints(*setpoints)
    n = rows.vehicle.shape[0]
    out = np.zeros(n, dtype=np.uint8)
    for r in range(n):
        m = rows.type_mask[r]
        if rows.frame[r] != 1 or (m & 24) == 24:
            out[r] = UNSUPPORTED
            continue
        if not (
            math.isfinite(rows.vx_m_s[r]) and math.isfinite(rows.vy_m_s[r]) and math.isfinite(rows.yaw_rate_rad_s[r])
        ):
            out[r] = NOT_FINITE
            continue
        a = rows.vehicle[r]
        setpoints.stamp_ms[a] = rows.time_boot_ms[r]
        if setpoints.mode[a] != guided_mode:
            continue
        setpoints.vn_m_s[a] = 0.0 if m & 8 else rows.vx_m_s[r]
        setpoints.ve_m_s[a] = 0.0 if m & 16 else rows.vy_m_s[r]
        setpoints.yaw_rate_rad_s[a] = 0.0 if m & 2048 else rows.yaw_rate_rad_s[r]
        setpoints.time_s[a] = t_s
    return out


def apply_setpoints(rows: SetpointRows, setpoints: Setpoints, guided_mode: int, t_s: float) -> np.ndarray:
    return _apply_setpoints(tuple(rows), tuple(setpoints), guided_mode, t_s)


@_jit
def _apply_commands(rows, targets, rule):
    rows, targets, rule = CommandRows(*rows), CommandTargets(*targets), CommandRule(*rule)
    n = rows.vehicle.shape[0]
    out = np.zeros(n, dtype=np.uint8)
    with_flags = rows.flags.shape[0] > 0
    for r in range(n):
        v = rows.value[r]
        if not math.isfinite(v):
            out[r] = 1
            continue
        a = rows.vehicle[r]
        targets.cmd_tick[a] = rows.tick[r]
        targets.value[a] = min(max(v, rule.lo), rule.hi)
        if with_flags:
            targets.radar_on[a] = (rows.flags[r] & rule.radar_bit) > 0
            targets.fire[a] = rows.flags[r] & rule.fire_mask
    return out


def apply_commands(rows: CommandRows, targets: CommandTargets, rule: CommandRule) -> np.ndarray:
    return _apply_commands(tuple(rows), tuple(targets), tuple(rule))
