"""The one codec both processes import: the dialect, framing, signing, units and a tick's values.

Each concern lives in its own module of ``sim_vehicles.protocol`` and is re-exported here, so
the links, the swarm and the tools write ``codec.NAME``:

- ``dialect``: ``cuas.xml`` generated with mavgen into the cache, ``crc_extra_table``;
- ``signing``: pymavlink endpoints (``make_mav``), MAVLink 2 signing keys, ``decode_datagram``;
- ``framer``: ``Framer``, one endpoint's fast framing and parsing, ``records``;
- ``framing``: the MAVLink 2 frame layout, ``frame_batch`` and ``scan_burst`` (many packets in
  one compiled pass);
- ``intake``: sorting a scanned burst for bulk filing;
- ``units``: the conversions at the boundary, the commands' values (``command_wire``,
  ``actions_from_wire``, ``roundtrip_actions``);
- ``detections``: detections on the wire (``DetWire``, ``detection_records``);
- ``views``: the allies' telemetry on the wire (``AllyWire``) and the ground station's view;
- ``batch``: the swarm's batch of a tick (``batch_payload``);
- ``records``: the wire's numbers and the passes' structured arguments.

Units change only at the MAVLink boundary (``units``), and the in-process link applies the very
same functions as the MAVLink link, so one seed gives bit-identical trajectories over both.
Every compiled pass has its readable reference in the module that owns it (``passes`` lists
them); ``CUAS_KERNELS=0`` runs the references.
"""

from __future__ import annotations

import zlib
from types import ModuleType

from sim_vehicles.protocol import passes
from sim_vehicles.protocol.batch import BATCH_FIELDS, batch_fields, batch_payload
from sim_vehicles.protocol.detections import (
    DetWire,
    det_info,
    det_resolution_mm,
    detection_records,
    detections_from_payloads,
    info_payload,
    info_slot,
    offsets_to_local,
    quantise_offsets,
)
from sim_vehicles.protocol.dialect import XML_PATH, cache_root, crc_extra_table, dialect, dialect_hash
from sim_vehicles.protocol.framer import Framer, records
from sim_vehicles.protocol.framing import frame_batch, scan_burst
from sim_vehicles.protocol.records import (
    A_EMP_USED,
    A_EO_ACTIVE,
    A_FUNCTIONAL,
    A_GCS_CONTROLLED,
    A_RADAR_ACTIVE,
    A_RADAR_ON,
    A_RF_ACTIVE,
    ALLY_BITS,
    DET_DTYPE,
    DET_PER_MSG,
    E_EMP,
    E_HACK,
    E_JAM,
    E_RADAR_ON,
    E_SPOOF,
    MODE_BRAKE,
    MODE_GUIDED,
    MODE_LOITER,
    MODE_NAMES,
    MODE_RTL,
    ActionColumns,
    AllyFields,
    AutopilotCommands,
    BatchHeads,
    BatchLayout,
    Burst,
    CommandValues,
    HotMessages,
    OwnCommands,
    Packets,
    ViewCodes,
    WorldValues,
)
from sim_vehicles.protocol.signing import (
    SigningError,
    decode_datagram,
    load_signing_key,
    make_mav,
    pack,
    signing_timestamp,
)
from sim_vehicles.protocol.units import (
    EARTH_RADIUS_M,
    FLIGHT_ALT_M,
    ORIGIN_ALT_M,
    ORIGIN_LAT_DEG,
    ORIGIN_LON_DEG,
    actions_from_wire,
    command_wire,
    effector_flags,
    f32,
    fleet_roundtrip,
    geodetic_to_local,
    heading_to_yaw,
    local_to_geodetic,
    roundtrip_actions,
    setpoint_action,
    tick_ms,
    vehicle_actions,
    velocity_setpoint,
    wrap,
    yaw_to_heading,
)
from sim_vehicles.protocol.views import AllyWire, wire_pos_local, wire_vel_local

__all__ = [
    "A_EMP_USED",
    "A_EO_ACTIVE",
    "A_FUNCTIONAL",
    "A_GCS_CONTROLLED",
    "A_RADAR_ACTIVE",
    "A_RADAR_ON",
    "A_RF_ACTIVE",
    "ALLY_BITS",
    "AUTOPILOT_COMPID",
    "BATCH_FIELDS",
    "CLOCK_COMPID",
    "CLOCK_SYSID",
    "DET_DTYPE",
    "DET_PER_MSG",
    "EARTH_RADIUS_M",
    "E_EMP",
    "E_HACK",
    "E_JAM",
    "E_RADAR_ON",
    "E_SPOOF",
    "FLEET_PER_MSG",
    "FLIGHT_ALT_M",
    "GCS_COMPID",
    "GCS_SYSID",
    "ID_SCENARIO",
    "MAX_ALLIES",
    "MODE_BRAKE",
    "MODE_GUIDED",
    "MODE_LOITER",
    "MODE_NAMES",
    "MODE_RTL",
    "ORIGIN_ALT_M",
    "ORIGIN_LAT_DEG",
    "ORIGIN_LON_DEG",
    "OUTCOME_CODES",
    "OUTCOME_NAMES",
    "PERIPHERAL_COMPID",
    "SCENARIO_TEXT_PER_MSG",
    "SENSOR_SYSID_BASE",
    "XML_PATH",
    "ActionColumns",
    "AllyFields",
    "AllyWire",
    "AutopilotCommands",
    "BatchHeads",
    "BatchLayout",
    "Burst",
    "CommandValues",
    "DetWire",
    "Framer",
    "HotMessages",
    "OwnCommands",
    "Packets",
    "SigningError",
    "ViewCodes",
    "WorldValues",
    "actions_from_wire",
    "batch_fields",
    "batch_payload",
    "cache_root",
    "command_wire",
    "crc_extra_table",
    "decode_datagram",
    "det_info",
    "det_resolution_mm",
    "detection_records",
    "detections_from_payloads",
    "dialect",
    "dialect_hash",
    "effector_flags",
    "f32",
    "fleet_roundtrip",
    "frame_batch",
    "framing_kernels",
    "geodetic_to_local",
    "heading_to_yaw",
    "info_payload",
    "info_slot",
    "load_signing_key",
    "local_to_geodetic",
    "make_mav",
    "offsets_to_local",
    "pack",
    "quantise_offsets",
    "records",
    "roundtrip_actions",
    "scan_burst",
    "scenario_announcement",
    "setpoint_action",
    "signing_timestamp",
    "tick_ms",
    "vehicle_actions",
    "velocity_setpoint",
    "wire_pos_local",
    "wire_vel_local",
    "wrap",
    "yaw_to_heading",
]

GCS_SYSID = 255
GCS_COMPID = 190  # MAV_COMP_ID_MISSIONPLANNER
AUTOPILOT_COMPID = 1
SENSOR_SYSID_BASE = 200  # ground sensor k (0-based) is sysid 201 + k
CLOCK_SYSID = 250
PERIPHERAL_COMPID = 158  # MAV_COMP_ID_PERIPHERAL: ground radars
CLOCK_COMPID = 250  # MAV_COMP_ID_SYSTEM_CONTROL: the simulation clock
MAX_ALLIES = SENSOR_SYSID_BASE  # sysids 1..200 are ally vehicles

ID_SCENARIO = 54008
SCENARIO_TEXT_PER_MSG = 180  # CUAS_SCENARIO.text
FLEET_PER_MSG = 30
OUTCOME_CODES = {None: 0, "success": 1, "defeat": 2, "timeout": 3}
OUTCOME_NAMES = {v: k for k, v in OUTCOME_CODES.items()}


def framing_kernels() -> ModuleType:
    """The protocol's passes by name (``passes``): each runs its compiled kernel (numba, imported
    at its first call) or, with ``CUAS_KERNELS=0``, its readable reference."""
    return passes


def scenario_announcement(
    text: str, *, name: str, seed: int, session: int, trial: int, speedup: float, n_allies: int, n_sensors: int
) -> list[tuple]:
    """The CUAS_SCENARIO messages that announce a trial, as ``(msgid, field values)`` for
    ``Framer.encode``: the scenario ``text`` (ASCII JSON) in parts, each with the trial's header."""
    raw = text.encode("ascii")
    chunks = [raw[i : i + SCENARIO_TEXT_PER_MSG] for i in range(0, len(raw), SCENARIO_TEXT_PER_MSG)] or [b""]
    if len(chunks) > 255:
        raise ValueError(f"a scenario of {len(raw)} bytes does not fit 255 CUAS_SCENARIO parts")
    digest = zlib.crc32(raw)
    head = (int(seed) & 0xFFFFFFFFFFFFFFFF, session, trial, digest, float(speedup), n_allies, n_sensors)
    return [(ID_SCENARIO, (*head, k, len(chunks), name.encode()[:32], c)) for k, c in enumerate(chunks)]
