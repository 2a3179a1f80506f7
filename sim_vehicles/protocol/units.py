"""Units change only here, at the MAVLink boundary, and the commands' values on both sides of it.

The world's local frame is x east, y north, angles counter-clockwise from east; MAVLink's local
frame is NED with yaw clockwise from north. Every value that crosses the wire is rounded the way
the wire rounds it (``float32`` fields), and the in-process link applies the very same functions,
so one seed gives bit-identical trajectories over both links.

The command passes (``command_fields`` on the ground station's side, ``action_fields`` and
``vehicle_fields`` on the vehicles', ``roundtrip_fields`` for the in-process link) are written
here with the conversions they are made of; ``sim_vehicles.protocol.kernels.units`` compiles
them (``CUAS_KERNELS=0`` runs these).
"""

from __future__ import annotations

import math

import numpy as np

from sim_vehicles.compiled import kernel
from sim_vehicles.protocol.records import (
    E_EMP,
    E_HACK,
    E_JAM,
    E_RADAR_ON,
    E_SPOOF,
    EFFECTOR_BITS,
    MODE_GUIDED,
    ActionColumns,
    AutopilotCommands,
    CommandValues,
)
from sim_vehicles.world import AllyActions

# a fixed geodetic origin for the local frame's (0, 0): ArduPilot SITL's default home (CMAC)
ORIGIN_LAT_DEG = -35.363261
ORIGIN_LON_DEG = 149.165230
ORIGIN_ALT_M = 584.0
FLIGHT_ALT_M = 50.0  # the world is 2-D: every drone flies at this height above home
EARTH_RADIUS_M = 6378137.0


def f32(x) -> np.ndarray:
    """What a MAVLink ``float`` field keeps of ``x`` (as float64 again)."""
    return np.asarray(x, dtype=np.float64).astype(np.float32).astype(np.float64)


def wrap(angle):
    """An angle into [-pi, pi): ``(angle + pi) mod 2 pi - pi``."""
    return (np.asarray(angle, dtype=np.float64) + math.pi) % (2.0 * math.pi) - math.pi


def heading_to_yaw(heading_rad):
    """Local heading (counter-clockwise from east) to NED yaw (clockwise from north)."""
    return wrap(math.pi / 2.0 - np.asarray(heading_rad, dtype=np.float64))


def yaw_to_heading(yaw_rad):
    return wrap(math.pi / 2.0 - np.asarray(yaw_rad, dtype=np.float64))


def tick_ms(tick: int, dt_s: float) -> int:
    """The vehicles' ``time_boot_ms``: the simulation clock, in ms (stamps a tick's messages)."""
    return int(round(tick * dt_s * 1000.0)) & 0xFFFFFFFF


def local_to_geodetic(pos_m) -> tuple[np.ndarray, np.ndarray]:
    """Flat-earth map of local metres to (lat_deg, lon_deg) around the fixed origin."""
    pos_m = np.asarray(pos_m, dtype=np.float64).reshape(-1, 2)
    lat = ORIGIN_LAT_DEG + np.degrees(pos_m[:, 1] / EARTH_RADIUS_M)
    lon = ORIGIN_LON_DEG + np.degrees(pos_m[:, 0] / (EARTH_RADIUS_M * math.cos(math.radians(ORIGIN_LAT_DEG))))
    return lat, lon


def geodetic_to_local(lat_deg, lon_deg) -> np.ndarray:
    y = np.radians(np.asarray(lat_deg, dtype=np.float64) - ORIGIN_LAT_DEG) * EARTH_RADIUS_M
    x = (
        np.radians(np.asarray(lon_deg, dtype=np.float64) - ORIGIN_LON_DEG)
        * EARTH_RADIUS_M
        * math.cos(math.radians(ORIGIN_LAT_DEG))
    )
    return np.stack((np.atleast_1d(x), np.atleast_1d(y)), axis=1)


# -- commands ------------------------------------------------------------------------------------


def velocity_setpoint(speed_ratio, move_angle_rad, v_max_m_s: float) -> tuple[np.ndarray, np.ndarray]:
    """The paper's (speed ratio, moving angle) as a NED velocity setpoint (vn, ve), float32."""
    sr = np.asarray(speed_ratio, dtype=np.float64)
    a = np.asarray(move_angle_rad, dtype=np.float64)
    speed = sr * v_max_m_s
    return f32(speed * np.sin(a)), f32(speed * np.cos(a))


def setpoint_action(vn_m_s, ve_m_s, v_max_m_s: float) -> tuple[np.ndarray, np.ndarray]:
    """A NED velocity setpoint as (speed ratio in [0, 1], moving angle); NaN is the caller's job."""
    vn = np.asarray(vn_m_s, dtype=np.float64)
    ve = np.asarray(ve_m_s, dtype=np.float64)
    speed = np.hypot(vn, ve)
    sr = np.clip(speed / v_max_m_s, 0.0, 1.0) if v_max_m_s > 0 else np.zeros_like(speed)
    return sr, np.arctan2(vn, ve)


def effector_flags(radar_on, emp, jam, spoof, hack) -> np.ndarray:
    """The effector switches (bool, or floats read as > 0.5) as CUAS_EFFECTOR_FLAGS bits."""
    b = [np.asarray(x, dtype=float) > 0.5 for x in (radar_on, emp, jam, spoof, hack)]
    return (b[0] * E_RADAR_ON + b[1] * E_EMP + b[2] * E_JAM + b[3] * E_SPOOF + b[4] * E_HACK).astype(np.uint8)


@kernel("sim_vehicles.protocol.kernels:command_fields")
def command_fields(actions: ActionColumns, v_max_m_s, v_as_max_rad_s):
    """The ground station's side: sanitized actions as the wire's values, ``vn, ve, yaw_rate,
    eo_rate, flags, gr_rate``: ``velocity_setpoint`` (from the angle's sine and cosine), the yaw
    rate ``-u^heading v_as``, the EO and radar rates as float32 keeps them, ``effector_flags``."""
    speed = actions.speed_ratio * v_max_m_s
    flags = effector_flags(actions.radar_on, actions.emp, actions.jam, actions.spoof, actions.hack)
    return (
        f32(speed * actions.sin_angle),
        f32(speed * actions.cos_angle),
        f32(-actions.heading_rate * v_as_max_rad_s),
        f32(actions.eo_rate),
        flags,
        f32(actions.gr_rate),
    )


@kernel("sim_vehicles.protocol.kernels:action_fields")
def action_fields(wire: CommandValues, v_max_m_s, v_as_max_rad_s):
    """The vehicles' side: what they make of the wire's values but the moving angle (numpy's
    ``arctan2(vn, ve)``, the caller's): the speed ratio ``clip(hypot(vn, ve) / v_max, 0, 1)``, the
    heading rate ``clip(-yaw_rate / v_as, -1, 1)`` (0 when a maximum is not > 0), the EO and
    radar rates clipped to [-1, 1] (NaN stays NaN), the effector bits as ``flags (5, N)``.
    Returns ``speed_ratio, heading_rate, eo_rate, flags, gr_rate``."""
    n = wire.vn_m_s.shape[0]
    speed_ratio = np.clip(np.hypot(wire.vn_m_s, wire.ve_m_s) / v_max_m_s, 0.0, 1.0) if v_max_m_s > 0 else np.zeros(n)
    heading_rate = np.clip(-wire.yaw_rate / v_as_max_rad_s, -1.0, 1.0) if v_as_max_rad_s > 0 else np.zeros(n)
    flags = (wire.flags[None, :] & EFFECTOR_BITS[:, None]) > 0
    return speed_ratio, heading_rate, np.clip(wire.eo_rate, -1.0, 1.0), flags, np.clip(wire.gr_rate, -1.0, 1.0)


@kernel("sim_vehicles.protocol.kernels:roundtrip_fields")
def roundtrip_fields(actions: ActionColumns, v_max_m_s, v_as_max_rad_s):
    """``command_fields`` then ``action_fields``: what the vehicles make of sanitized actions
    (the in-process link). Returns ``vn, ve`` (for the moving angle) and ``action_fields``'."""
    vn, ve, yaw_rate, eo_rate, flags, gr_rate = command_fields(actions, v_max_m_s, v_as_max_rad_s)
    wire = CommandValues(vn, ve, yaw_rate, eo_rate, flags, gr_rate)
    return (vn, ve, *action_fields(wire, v_max_m_s, v_as_max_rad_s))


@kernel("sim_vehicles.protocol.kernels:vehicle_fields")
def vehicle_fields(autopilots: AutopilotCommands, tick, t_s, gr_rate, v_max_m_s, v_as_max_rad_s):
    """``AllyAutopilots.actions``' wire values, then ``action_fields`` on them: the effector bits
    of a command for this ``tick`` and the radar switch; the velocity setpoint and yaw rate where
    fresh (GUIDED, and ``t_s - setpoint_time_s <= timeout_s``), else zero. Returns ``vn, ve``
    (for the moving angle) and ``action_fields``'."""
    a = autopilots
    fresh = (a.mode == MODE_GUIDED) & (t_s - a.setpoint_time_s <= a.timeout_s)
    flags = np.where(a.cmd_tick == tick, a.fire, 0).astype(np.uint8) | (
        a.radar_on.astype(np.uint8) * np.uint8(E_RADAR_ON)
    )
    vn, ve = np.where(fresh, a.setpoint_vn_m_s, 0.0), np.where(fresh, a.setpoint_ve_m_s, 0.0)
    wire = CommandValues(vn, ve, np.where(fresh, a.setpoint_yaw_rate, 0.0), a.eo_rate, flags, gr_rate)
    return (vn, ve, *action_fields(wire, v_max_m_s, v_as_max_rad_s))


def _columns(actions: AllyActions) -> ActionColumns:
    """Sanitized actions as ``command_fields`` reads them."""
    act = actions.sanitized()
    a = act.move_angle_rad
    return ActionColumns(
        act.speed_ratio,
        np.sin(a),
        np.cos(a),
        act.heading_rate,
        act.eo_rate,
        act.radar_on,
        act.emp,
        act.jam,
        act.spoof,
        act.hack,
        act.gr_rate,
    )


def command_wire(actions, v_max_m_s: float, v_as_max_rad_s: float) -> dict[str, np.ndarray]:
    """``AllyActions`` as the values our GCS puts on the wire (sanitised first: no NaN leaves),
    ``command_fields``'."""
    vn, ve, yaw_rate, eo_rate, flags, gr_rate = command_fields(
        _columns(actions), float(v_max_m_s), float(v_as_max_rad_s)
    )
    return {"vn": vn, "ve": ve, "yaw_rate": yaw_rate, "eo_rate": eo_rate, "flags": flags, "gr_rate": gr_rate}


def vehicle_actions(vn, ve, sr, rate, eo, flags, gr) -> AllyActions:
    """The ``AllyActions`` of the vehicles' side from ``action_fields``' values (and the NED
    velocity ``vn, ve`` they came from: the moving angle is numpy's ``arctan2`` of it)."""
    return AllyActions(
        speed_ratio=sr,
        move_angle_rad=np.arctan2(vn, ve),
        heading_rate=rate,
        eo_rate=eo,
        radar_on=flags[0],
        emp=flags[1],
        jam=flags[2],
        spoof=flags[3],
        hack=flags[4],
        gr_rate=gr,
    )


def actions_from_wire(wire: dict[str, np.ndarray], v_max_m_s: float, v_as_max_rad_s: float) -> AllyActions:
    """What a vehicle makes of the wire values: the ``AllyActions`` the world is stepped with
    (``action_fields`` and numpy's ``arctan2``)."""
    f64 = np.float64
    cols = [np.asarray(wire[k], dtype=f64) for k in ("vn", "ve", "yaw_rate", "eo_rate")]
    flags = np.asarray(wire["flags"], dtype=np.uint8)
    if any(c.shape != flags.shape for c in cols) or flags.ndim != 1:
        raise ValueError(
            f"command wire: the per-vehicle arrays differ in shape ({', '.join(str(c.shape) for c in [*cols, flags])})"
        )
    values = CommandValues(
        cols[0], cols[1], cols[2], cols[3], flags, np.asarray(wire["gr_rate"], dtype=f64).reshape(-1)
    )
    sr, rate, eo, fl, gr = action_fields(values, float(v_max_m_s), float(v_as_max_rad_s))
    return vehicle_actions(cols[0], cols[1], sr, rate, eo, fl, gr)


def roundtrip_actions(actions, v_max_m_s: float, v_as_max_rad_s: float) -> AllyActions:
    """The actions as they arrive at the vehicles after crossing the wire:
    ``actions_from_wire(command_wire(...))`` in one pass (``roundtrip_fields``)."""
    return vehicle_actions(*roundtrip_fields(_columns(actions), float(v_max_m_s), float(v_as_max_rad_s)))


def fleet_roundtrip(vel_m_s) -> np.ndarray:
    """Red link: the attacker's (E, 2) local velocity command as the enemy vehicles receive it."""
    v = np.asarray(vel_m_s, dtype=np.float64).reshape(-1, 2)
    return f32(v)  # each element as a float keeps it
