"""The autopilots' bulk intake: rows of setpoints and per-tick commands, in arrival order, applied
one after the other as ``AllyAutopilots.setpoint`` and ``ally_command`` apply one (the readable
forms of the kernels ``apply_setpoints`` and ``apply_commands`` of ``sim_vehicles.kernels``).

The targets' arrays are changed in place; what each row came to is returned for the caller's
counters of bad input.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from sim_vehicles.compiled import kernel

TAKEN, UNSUPPORTED, NOT_FINITE = 0, 1, 2  # what ``apply_setpoints`` made of a row


class SetpointRows(NamedTuple):
    """SET_POSITION_TARGET_LOCAL_NED messages, one row each, in arrival order."""

    vehicle: np.ndarray  # (R,) int64 ally index
    time_boot_ms: np.ndarray  # (R,) int64
    frame: np.ndarray  # (R,) int64 coordinate frame (1: LOCAL_NED)
    type_mask: np.ndarray  # (R,) int64 (8, 16, 2048: ignore vx, vy, yaw rate)
    vx_m_s: np.ndarray  # (R,) north
    vy_m_s: np.ndarray  # (R,) east
    yaw_rate_rad_s: np.ndarray  # (R,)


class Setpoints(NamedTuple):
    """The autopilots' setpoint state (``AllyAutopilots``' arrays, changed in place)."""

    stamp_ms: np.ndarray  # (N,) int64 time_boot_ms of the last setpoint taken
    mode: np.ndarray  # (N,) int flight mode (read only)
    vn_m_s: np.ndarray  # (N,)
    ve_m_s: np.ndarray  # (N,)
    yaw_rate_rad_s: np.ndarray  # (N,)
    time_s: np.ndarray  # (N,) simulation time of the last setpoint


class CommandRows(NamedTuple):
    """Per-tick commands (CUAS_ALLY_COMMAND or a ground radar's rate), one row each, in arrival order."""

    vehicle: np.ndarray  # (R,) int64 index of the ally or the radar
    tick: np.ndarray  # (R,) int64 the tick the command is for
    value: np.ndarray  # (R,) the EO rate or the radar's rate
    flags: np.ndarray  # (R,) int64 the ally command's bits; empty for the radars' rates


class CommandTargets(NamedTuple):
    """The arrays the commands set (changed in place; ``radar_on`` and ``fire`` unused without flags)."""

    cmd_tick: np.ndarray  # (N,) int64
    value: np.ndarray  # (N,)
    radar_on: np.ndarray  # (N,) bool
    fire: np.ndarray  # (N,) uint8 effector bits


class CommandRule(NamedTuple):
    """How a command row is read: its radar bit and effector bits, the range its value is clipped to."""

    radar_bit: int
    fire_mask: int
    lo: float
    hi: float


@kernel("sim_vehicles.kernels:apply_setpoints")
def apply_setpoints(rows: SetpointRows, setpoints: Setpoints, guided_mode: int, t_s: float) -> np.ndarray:
    """Each row as ``AllyAutopilots.setpoint``: a LOCAL_NED velocity setpoint with finite values is
    stamped; in GUIDED it becomes the velocity (the masked components 0) at time ``t_s``. Returns
    per row TAKEN, UNSUPPORTED (not a LOCAL_NED velocity setpoint) or NOT_FINITE (uint8)."""
    out = np.zeros(rows.vehicle.shape[0], dtype=np.uint8)
    for r in range(out.shape[0]):
        mask = int(rows.type_mask[r])
        if rows.frame[r] != 1 or (mask & 24) == 24:
            out[r] = UNSUPPORTED
            continue
        vx, vy, rate = float(rows.vx_m_s[r]), float(rows.vy_m_s[r]), float(rows.yaw_rate_rad_s[r])
        if not (math.isfinite(vx) and math.isfinite(vy) and math.isfinite(rate)):
            out[r] = NOT_FINITE
            continue
        a = rows.vehicle[r]
        setpoints.stamp_ms[a] = rows.time_boot_ms[r]
        if setpoints.mode[a] != guided_mode:
            continue
        setpoints.vn_m_s[a] = 0.0 if mask & 8 else vx
        setpoints.ve_m_s[a] = 0.0 if mask & 16 else vy
        setpoints.yaw_rate_rad_s[a] = 0.0 if mask & 2048 else rate
        setpoints.time_s[a] = t_s
    return out


@kernel("sim_vehicles.kernels:apply_commands")
def apply_commands(rows: CommandRows, targets: CommandTargets, rule: CommandRule) -> np.ndarray:
    """Each row as ``AllyAutopilots.ally_command``: a finite value sets ``cmd_tick`` and the value
    clipped to ``[lo, hi]``, and with flags (an ally's command) its radar switch and effector bits.
    Returns per row 1 for a value that is not finite (not taken), else 0 (uint8)."""
    out = np.zeros(rows.vehicle.shape[0], dtype=np.uint8)
    with_flags = rows.flags.shape[0] > 0
    for r in range(out.shape[0]):
        v = float(rows.value[r])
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
