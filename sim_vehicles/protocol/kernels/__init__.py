"""The compiled passes of the protocol (numba, compiled once, cached on disk), by name.

Each replaces, with the same signature and the same bits, the readable reference of that name
(``@kernel("sim_vehicles.protocol.kernels:NAME")``) in the production module that owns it:
``framing`` (frames and datagrams), ``intake`` (sorting a scanned burst), ``units`` (the
commands' values), ``detections``, ``views`` and ``batch`` (a tick's values, compiled together
in ``kernels.tick``). ``python -m sim_vehicles.protocol.kernels`` compiles them all (``make
kernels`` does).

A pass that takes NamedTuples is entered here: the wrapper of its name hands each one to the
compiled ``enter_NAME`` as a plain tuple, which rebuilds it and calls the pass. Numba types a
plain tuple of arrays in its C dispatcher but a NamedTuple in Python, about 1.5 us more a call,
and a lockstep tick makes a dozen such calls.
"""

from __future__ import annotations

import numpy as np

from sim_vehicles.protocol.kernels import framing as _framing
from sim_vehicles.protocol.kernels import intake as _intake
from sim_vehicles.protocol.kernels import tick as _tick
from sim_vehicles.protocol.kernels import units as _units
from sim_vehicles.protocol.kernels.framing import crc_accumulate, datagrams, gather_payloads, scan_datagrams
from sim_vehicles.protocol.kernels.intake import senders
from sim_vehicles.protocol.kernels.tick import (
    allies_view,
    detection_heads,
    pack_detections,
    scan_detections,
    scan_layout,
    unpack_detections,
)
from sim_vehicles.protocol.records import (
    DET_DTYPE,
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

__all__ = [
    "crc_accumulate",
    "frame_packets",
    "datagrams",
    "frame_datagrams",
    "scan_datagrams",
    "gather_payloads",
    "own_commands",
    "sort_burst",
    "senders",
    "command_fields",
    "action_fields",
    "roundtrip_fields",
    "vehicle_fields",
    "quantise_detections",
    "scan_detections",
    "detection_heads",
    "pack_detections",
    "unpack_detections",
    "ally_telemetry",
    "wire_values",
    "allies_view",
    "scan_layout",
    "inproc_view",
    "wire_view",
    "tick_payloads",
    "compile_all",
]


# -- the passes that take NamedTuples, entered with plain tuples ---------------------------------------------


def frame_packets(packets, crc_extra, senders, out, bounds):
    return _framing.enter_frame_packets(tuple(packets), crc_extra, senders, out, bounds)


def frame_datagrams(packets, crc_table, group, senders, max_size):
    return _framing.enter_frame_datagrams(tuple(packets), crc_table, group, senders, max_size)


def own_commands(burst, receiver_kind, receiver_sysid, commands):
    return _intake.enter_own_commands(tuple(burst), receiver_kind, receiver_sysid, tuple(commands))


def sort_burst(burst, known, hot):
    return _intake.enter_sort_burst(tuple(burst), known, tuple(hot))


def command_fields(actions, v_max_m_s, v_as_max_rad_s):
    return _units.enter_command_fields(tuple(actions), v_max_m_s, v_as_max_rad_s)


def action_fields(wire, v_max_m_s, v_as_max_rad_s):
    return _units.enter_action_fields(tuple(wire), v_max_m_s, v_as_max_rad_s)


def roundtrip_fields(actions, v_max_m_s, v_as_max_rad_s):
    return _units.enter_roundtrip_fields(tuple(actions), v_max_m_s, v_as_max_rad_s)


def vehicle_fields(autopilots, tick, t_s, gr_rate, v_max_m_s, v_as_max_rad_s):
    return _units.enter_vehicle_fields(tuple(autopilots), tick, t_s, gr_rate, v_max_m_s, v_as_max_rad_s)


def ally_telemetry(world):
    return _tick.enter_ally_telemetry(tuple(world))


def quantise_detections(world, endpoint_pos):
    return _tick.enter_quantise_detections(tuple(world), endpoint_pos)


def wire_values(world):
    return _tick.enter_wire_values(tuple(world))


def inproc_view(world, gr_active, codes):
    return _tick.enter_inproc_view(tuple(world), gr_active, tuple(codes))


def wire_view(telemetry, gr_pos, gr_active, detections, parts, res_mm, codes):
    return _tick.enter_wire_view(tuple(telemetry), gr_pos, gr_active, detections, parts, res_mm, tuple(codes))


def tick_payloads(world, heads, layout):
    return _tick.enter_tick_payloads(tuple(world), tuple(heads), tuple(layout))


def _world(n: int = 1) -> WorldValues:
    """World values of the types ``vehicles.wire_args`` gives."""
    f1, f2, b1, i1 = np.zeros(n), np.zeros((n, 2)), np.ones(n, dtype=np.bool_), np.zeros(n, dtype=np.int64)
    return WorldValues(f2, f2, f1, f1, b1, b1, b1, b1, np.zeros(6, dtype=np.int64), f2, i1, f2, i1, i1, i1, 100)


def _burst(buf: np.ndarray) -> Burst:
    """A burst of the types ``framing.scan_burst`` gives (its arrays come from ``scan_datagrams``)."""
    i1, b1 = np.zeros(1, dtype=np.int64), np.ones(1, dtype=np.bool_)
    return Burst(bytes(buf), buf, i1, i1, i1, i1, i1, b1, i1, i1, b1)


def compile_all() -> None:
    """Compile (or load from the cache) every kernel with the argument types the callers use."""
    u8, i1, b1, f1 = np.zeros(64, dtype=np.uint8), np.zeros(1, dtype=np.int64), np.ones(1, dtype=np.bool_), np.zeros(1)
    i3 = np.zeros(3, dtype=np.int64)
    packets = Packets(u8, i1, i1 + 1, i1, i1)
    frame_packets(
        packets, i1, np.zeros((1, 3), dtype=np.int64), np.zeros(64, dtype=np.uint8), np.zeros(2, dtype=np.int64)
    )
    datagrams(np.zeros(2, dtype=np.int64), i1, 1400)
    frame_datagrams(packets, np.zeros(65536, dtype=np.int64), i1, np.zeros((1, 3), dtype=np.int64), 1400)
    for buf in (u8, np.frombuffer(bytes(64), dtype=np.uint8)):  # a received datagram's bytes are read-only
        scan_datagrams(buf, np.array([0, 64], dtype=np.int64), np.full(65536, -1, dtype=np.int64))
        gather_payloads(buf, i1, i1, 28)
    burst = _burst(np.frombuffer(bytes(64), dtype=np.uint8))
    own_commands(burst, i1, i1, OwnCommands(i3, i3, i3))
    sort_burst(burst, b1, HotMessages(i1[:1].repeat(2), i1.repeat(2) + 4, i1.repeat(2), np.zeros(2)))
    senders(i1, b1, b1)
    scan_detections(i1, i1, i1, np.zeros((1, 2), dtype=np.int16), u8[:1], np.zeros((1, 2)), 0.1)
    rec = np.zeros(1, dtype=DET_DTYPE)
    detection_heads(rec, np.zeros(2, dtype=np.int64))
    pack_detections(rec, i1, np.zeros(2, dtype=np.int64), i1, np.zeros((1, 2), dtype=np.int16), u8[:1])
    unpack_detections(
        np.frombuffer(bytes(DET_DTYPE.itemsize), dtype=DET_DTYPE), np.ones(1, dtype=np.int64)
    )  # read-only
    actions = ActionColumns(f1, f1, f1, f1, f1, b1, b1, b1, b1, b1, f1)
    command_fields(actions, 1.0, 1.0)
    action_fields(CommandValues(f1, f1, f1, f1, u8[:1], f1), 1.0, 1.0)
    roundtrip_fields(actions, 1.0, 1.0)
    vehicle_fields(AutopilotCommands(i1, u8[:1], b1, i1, f1, f1, f1, f1, f1, f1), 1, 1.0, f1, 1.0, 1.0)
    world = _world()
    codes = ViewCodes(i3, i3, i3, 0)
    ally_telemetry(world)
    quantise_detections(world, np.zeros((1, 2)))
    wire_values(world)
    allies_view(f1, f1, f1, f1, f1, u8[:1], i3)
    scan_layout(np.zeros(4, dtype=np.int64), u8[:1], i3, i3, b1, 0, 1)
    inproc_view(world, b1, codes)
    tick_payloads(
        world,
        BatchHeads(1, 1, -50.0, f1, b1, f1),
        BatchLayout(np.zeros(5, dtype=np.int64) + 8, np.zeros((5, 8), dtype=np.int64), np.zeros(5, dtype=np.int64)),
    )
    # the MAVLink link's payloads: fields of read-only records (np.frombuffer of received bytes); a
    # field of one record is contiguous, of several strided
    for n in (1, 2):
        lp = np.frombuffer(
            bytes(28 * n),
            dtype=[("t", "<u4"), ("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("vx", "<f4"), ("vy", "<f4"), ("vz", "<f4")],
        )
        al = np.frombuffer(
            bytes(18 * n), dtype=[("reward", "<f8"), ("tick", "<u4"), ("eo", "<f4"), ("flags", "u1"), ("parts", "u1")]
        )
        telemetry = AllyFields(lp["x"], lp["y"], lp["vx"], lp["vy"], lp["z"], al["eo"], al["flags"])
        for det in (np.frombuffer(bytes(DET_DTYPE.itemsize), dtype=DET_DTYPE), np.frombuffer(b"", dtype=DET_DTYPE)):
            wire_view(telemetry, np.zeros((1, 2)), b1, det, np.zeros(2, dtype=np.int64), 100, codes)
