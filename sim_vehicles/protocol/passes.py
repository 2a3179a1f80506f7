"""Every pass of the protocol by name, as ``codec.framing_kernels()`` gives them to the links.

Each is a ``sim_vehicles.compiled.Kernel``: its readable reference lives in the module that owns
it (below), the compiled form of the same name in ``sim_vehicles.protocol.kernels``, and a call
runs the compiled one unless ``CUAS_KERNELS=0``.
"""

from __future__ import annotations

from sim_vehicles.protocol.batch import tick_payloads
from sim_vehicles.protocol.detections import (
    detection_heads,
    pack_detections,
    quantise_detections,
    scan_detections,
    unpack_detections,
)
from sim_vehicles.protocol.framing import (
    crc_accumulate,
    datagrams,
    frame_datagrams,
    frame_packets,
    gather_payloads,
    scan_datagrams,
)
from sim_vehicles.protocol.intake import own_commands, senders, sort_burst
from sim_vehicles.protocol.units import action_fields, command_fields, roundtrip_fields, vehicle_fields
from sim_vehicles.protocol.views import allies_view, ally_telemetry, inproc_view, scan_layout, wire_values, wire_view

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
]
