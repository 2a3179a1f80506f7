"""The wire's numbers and the structured arguments of the codec's passes (readable and compiled).

Only numpy here: the compiled passes (``sim_vehicles.protocol.kernels``) and their readable
references (``framing``, ``intake``, ``units``, ``detections``, ``views``, ``batch``) import it
alike. A pass takes a few of these NamedTuples (numba types them field by field) instead of a
long row of arrays; a record array (``DET_DTYPE``) where the wire has one.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

# -- the wire's numbers ----------------------------------------------------------------------------

DET_PER_MSG = 48
"""Detections per CUAS_DETECTIONS message."""

# CUAS_DETECTIONS in wire order, as a numpy record: both ends build and read them in bulk
DET_DTYPE = np.dtype(
    [
        ("tick", "<u4"),
        ("res_mm", "<u2"),
        ("dx", "<i2", (DET_PER_MSG,)),
        ("dy", "<i2", (DET_PER_MSG,)),
        ("part", "u1"),
        ("parts", "u1"),
        ("count", "u1"),
        ("info", "u1", (DET_PER_MSG,)),
    ]
)

# ArduCopter flight modes (HEARTBEAT custom_mode with MAV_AUTOPILOT_ARDUPILOTMEGA)
MODE_GUIDED, MODE_LOITER, MODE_RTL, MODE_BRAKE = 4, 5, 6, 17
MODE_NAMES = {MODE_GUIDED: "GUIDED", MODE_LOITER: "LOITER", MODE_RTL: "RTL", MODE_BRAKE: "BRAKE"}

# CUAS_ALLY_FLAGS / CUAS_EFFECTOR_FLAGS
A_FUNCTIONAL, A_RADAR_ON, A_EMP_USED, A_GCS_CONTROLLED = 1, 2, 4, 8
A_RADAR_ACTIVE, A_EO_ACTIVE, A_RF_ACTIVE = 16, 32, 64
E_RADAR_ON, E_EMP, E_JAM, E_SPOOF, E_HACK = 1, 2, 4, 8, 16
EFFECTOR_BITS = np.array([E_RADAR_ON, E_EMP, E_JAM, E_SPOOF, E_HACK], dtype=np.int64)
"""The effector flags in the order of ``AllyActions``: radar on, EMP, jam, spoof, hack."""

ALLY_BITS = np.array(
    [A_FUNCTIONAL, A_RADAR_ON, A_EMP_USED, A_GCS_CONTROLLED, A_RADAR_ACTIVE, A_EO_ACTIVE | A_RF_ACTIVE], dtype=np.int64
)
"""The status bits an ally's telemetry sets: functional, radar on, EMP used, GCS controlled,
radar active (functional with its radar on), EO and RF active (functional)."""


# -- framing -------------------------------------------------------------------------------------


class Packets(NamedTuple):
    """Packets to frame: packet ``k`` is message ``msgid[k]`` with the payload
    ``payload[start[k]:start[k] + size[k]]`` (wire order, trailing zeros not yet cut), sent by
    endpoint ``sender[k]`` (a row of the senders' table: next sequence number, sysid, compid)."""

    payload: np.ndarray  # uint8
    start: np.ndarray  # int64
    size: np.ndarray  # int64
    msgid: np.ndarray  # int64
    sender: np.ndarray  # int64


class Burst(NamedTuple):
    """The packets of a burst of datagrams (``framing.scan_burst``): per packet its place in
    ``blob`` (``buf`` is the same bytes as an array), header fields and datagram; ``ok`` where
    it passed every check; the bad packets of each datagram."""

    blob: bytes
    buf: np.ndarray  # uint8, read-only
    start: np.ndarray  # int64: the packet's first byte (0xFD)
    plen: np.ndarray  # int64: payload length on the wire
    msgid: np.ndarray  # int64
    sysid: np.ndarray  # int64
    compid: np.ndarray  # int64
    signed: np.ndarray  # bool
    dgram: np.ndarray  # int64: the datagram it came in
    bad: np.ndarray  # int64, per datagram
    ok: np.ndarray  # bool


class OwnCommands(NamedTuple):
    """The per-tick commands the swarm files in bulk: message ``ids[c]`` to an endpoint of kind
    ``kinds[c]``, its ``target_system`` byte at ``target_at[c]`` of the payload."""

    ids: np.ndarray  # int64
    kinds: np.ndarray  # int64
    target_at: np.ndarray  # int64


class HotMessages(NamedTuple):
    """The per-tick messages the ground station files in bulk: message ``ids[h]`` of
    ``sizes[h]`` payload bytes, its tick the uint32 at byte ``tick_at[h]``, divided by
    ``tick_ms[h]`` when that is > 0 (a ``time_boot_ms``)."""

    ids: np.ndarray  # int64
    sizes: np.ndarray  # int64
    tick_at: np.ndarray  # int64
    tick_ms: np.ndarray  # float64


# -- the boundary's values --------------------------------------------------------------------------


class ActionColumns(NamedTuple):
    """Sanitized ``AllyActions`` as the command pass reads them: the moving angle as its sine
    and cosine (numpy's), the effector switches as given (bool, or floats read as > 0.5)."""

    speed_ratio: np.ndarray
    sin_angle: np.ndarray
    cos_angle: np.ndarray
    heading_rate: np.ndarray
    eo_rate: np.ndarray
    radar_on: np.ndarray
    emp: np.ndarray
    jam: np.ndarray
    spoof: np.ndarray
    hack: np.ndarray
    gr_rate: np.ndarray


class CommandValues(NamedTuple):
    """A tick's commands as they cross the wire: the NED velocity setpoint, yaw rate and EO rate
    per ally, the effector flags (uint8), the ground radars' rates."""

    vn_m_s: np.ndarray
    ve_m_s: np.ndarray
    yaw_rate: np.ndarray
    eo_rate: np.ndarray
    flags: np.ndarray
    gr_rate: np.ndarray


class AutopilotCommands(NamedTuple):
    """What each ally's autopilot holds of its commands (``AllyAutopilots``): the tick and bits
    of its last effector command, its radar switch, flight mode, and last velocity setpoint with
    its time and timeout, its EO rate."""

    cmd_tick: np.ndarray  # int64
    fire: np.ndarray  # uint8
    radar_on: np.ndarray  # bool
    mode: np.ndarray  # int64
    setpoint_time_s: np.ndarray
    timeout_s: np.ndarray
    setpoint_vn_m_s: np.ndarray
    setpoint_ve_m_s: np.ndarray
    setpoint_yaw_rate: np.ndarray
    eo_rate: np.ndarray


# -- a tick's values --------------------------------------------------------------------------------


class WorldValues(NamedTuple):
    """What of a world crosses the wire in a tick (``vehicles.wire_args``): the allies' state,
    the status bits they set (``ALLY_BITS``), the ground radars' positions, the detections and
    the sensor table they refer to, and the detections' resolution on the wire."""

    pos_m: np.ndarray  # (N, 2)
    vel_m_s: np.ndarray  # (N, 2)
    heading_rad: np.ndarray
    eo_rad: np.ndarray
    functional: np.ndarray  # bool
    radar_on: np.ndarray  # bool
    emp_used: np.ndarray  # bool
    gcs_controlled: np.ndarray  # bool
    ally_bits: np.ndarray  # int64 (6,)
    gr_pos_m: np.ndarray  # (G, 2)
    det_sensor: np.ndarray  # int64: the sensor (row of the table) of each detection
    det_pos_m: np.ndarray  # (K, 2)
    det_payload: np.ndarray  # int64
    sensor_kind: np.ndarray  # int64
    sensor_owner: np.ndarray  # int64
    res_mm: int


class AllyFields(NamedTuple):
    """The allies' telemetry fields as they arrived (LOCAL_POSITION_NED, ATTITUDE,
    CUAS_ALLY_STATE; float32 or float64), their status flags (uint8)."""

    north_m: np.ndarray
    east_m: np.ndarray
    vn_m_s: np.ndarray
    ve_m_s: np.ndarray
    yaw_rad: np.ndarray
    eo_rad: np.ndarray
    flags: np.ndarray


class ViewCodes(NamedTuple):
    """How the ground station reads the status flags (``sim_vehicles.ticks``): the bits of
    functional, radar on and EMP used; each sensor slot's bit and kind code; the ground radars'
    kind code."""

    status_bits: np.ndarray  # int64 (3,)
    slot_bits: np.ndarray  # int64
    slot_codes: np.ndarray  # int64
    gr_code: int


class BatchLayout(NamedTuple):
    """The swarm's batch as the dialect lays it out (``batch.batch_fields``): per block (radar
    state, position, attitude, ally state, detections) its payload size, the byte offset of each
    field it writes, and its message id."""

    size: np.ndarray  # int64 (5,)
    at: np.ndarray  # int64 (5, 8)
    ids: np.ndarray  # int64 (5,)


class BatchHeads(NamedTuple):
    """What a tick's batch carries beside the world's wire values: the tick, the vehicles'
    ``time_boot_ms``, the flight altitude's NED z, the ground radars' headings and activity, the
    allies' rewards."""

    tick: int
    time_boot_ms: int
    z_m: float
    gr_heading_rad: np.ndarray
    gr_active: np.ndarray  # bool
    ally_rewards: np.ndarray
