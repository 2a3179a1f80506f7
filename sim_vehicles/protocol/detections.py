"""Detections on the wire: int16 offsets from their sensor's wire position, an info byte, packed
``DET_PER_MSG`` to a CUAS_DETECTIONS message (``DET_DTYPE``), endpoint by endpoint.

A detection of ground radar ``g`` belongs to endpoint ``g``; one of ally ``i``'s radar, EO or RF
sensor to endpoint ``n_gr + i``, in slot 0, 1 or 2. The info byte holds the slot in its low
nibble and the payload + 1 (0: not identified) in its high one. The passes written here
(``quantise_detections``, ``scan_detections``, ``detection_heads``, ``pack_detections``,
``unpack_detections``) are compiled by ``sim_vehicles.protocol.kernels.tick``; ``CUAS_KERNELS=0``
runs these.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim_vehicles.compiled import kernel
from sim_vehicles.protocol.records import DET_DTYPE, DET_PER_MSG, WorldValues


def det_resolution_mm(max_range_m: float) -> int:
    """Length of one int16 unit of a detection offset: 0.1 m unless a sensor reaches further."""
    need = (max_range_m * 1.25 + 50.0) / 32767.0 * 1000.0
    return int(max(100, math.ceil(need)))


def quantise_offsets(det_pos_m, sensor_pos_m, res_mm: int) -> np.ndarray:
    """(K, 2) int16 offsets of detections from their sensors' (wire) positions."""
    rel = (np.asarray(det_pos_m, dtype=np.float64) - np.asarray(sensor_pos_m, dtype=np.float64)) * (1000.0 / res_mm)
    return np.clip(np.rint(rel), -32767, 32767).astype(np.int16)


def offsets_to_local(offsets, sensor_pos_m, res_mm: int) -> np.ndarray:
    return np.asarray(sensor_pos_m, dtype=np.float64) + np.asarray(offsets, dtype=np.float64) * (res_mm / 1000.0)


def det_info(slot, payload) -> np.ndarray:
    """Low nibble: sensor slot of the endpoint; high nibble: payload + 1 (0 = not identified)."""
    return ((np.asarray(payload, dtype=np.int64) + 1) << 4 | np.asarray(slot, dtype=np.int64)).astype(np.uint8)


def info_slot(info) -> np.ndarray:
    return np.asarray(info, dtype=np.int64) & 0x0F


def info_payload(info) -> np.ndarray:
    return (np.asarray(info, dtype=np.int64) >> 4) - 1


@dataclass
class DetWire:
    """One tick's detections as they cross the wire, grouped by endpoint.

    ``bounds[e]:bounds[e+1]`` are the rows of endpoint ``e`` (ground sensors first, then allies),
    in the sensor order of the world; ``offsets`` are relative to the sensor's wire position.
    Ground radar ``g`` is sensor row ``g``; ally ``i``'s radar, EO and RF are rows
    ``n_gr + 3 i + (0, 1, 2)`` and go in slots 0, 1, 2 of that ally's messages
    (``vehicles.world_wire`` computes them, ``quantise_detections``).
    """

    res_mm: int
    endpoint: np.ndarray  # (K,) endpoint index: ground sensor g -> g, ally i -> n_gr + i
    offsets: np.ndarray  # (K, 2) int16 (east, north)
    info: np.ndarray  # (K,) uint8
    bounds: np.ndarray  # (n_gr + N + 1,)


@kernel("sim_vehicles.protocol.kernels:quantise_detections")
def quantise_detections(world: WorldValues, endpoint_pos):
    """Each detection's endpoint (ground sensor ``g``: ``g``; a sensor of ally ``i``: ``n_gr + i``),
    its offset from the endpoint's wire position ``endpoint_pos`` (``quantise_offsets``) and its
    info byte (``det_info``, the slot of an ally's sensor its kind - 1). Returns ``endpoint,
    offsets, info``."""
    n_gr = world.gr_pos_m.shape[0]
    sensor = world.det_sensor
    on_ground = sensor < n_gr
    endpoint = np.where(on_ground, sensor, n_gr + world.sensor_owner[sensor])
    slot = np.where(on_ground, 0, world.sensor_kind[sensor] - 1)
    offsets = quantise_offsets(world.det_pos_m, endpoint_pos[endpoint], world.res_mm)
    return endpoint, offsets.reshape(-1, 2), det_info(slot, world.det_payload)


@kernel("sim_vehicles.protocol.kernels:scan_detections")
def scan_detections(lo, hi, endpoint, offsets, info, endpoint_pos, scale):
    """The detections of each scan (rows ``lo[s]:hi[s]`` of a tick's, in scan order) in the local
    frame, ``endpoint_pos[endpoint] + offsets * scale`` (``offsets_to_local``), and their payloads
    (``info_payload``). Returns ``pos, payload``."""
    rows = np.concatenate([np.arange(a, b) for a, b in zip(lo.tolist(), hi.tolist())] + [np.zeros(0, dtype=np.int64)])
    pos = endpoint_pos[endpoint[rows]] + offsets[rows].astype(np.float64) * scale
    return pos.reshape(-1, 2), info_payload(info[rows])


@kernel("sim_vehicles.protocol.kernels:detection_heads")
def detection_heads(records, bounds):
    """The per-message fields of one tick's CUAS_DETECTIONS ``records`` (``DET_DTYPE``), endpoint
    by endpoint: endpoint ``e``'s ``n = bounds[e + 1] - bounds[e]`` detections go in
    ``ceil(n / DET_PER_MSG)`` parts numbered from 0, each with their number and its count."""
    n = np.diff(bounds)  # each endpoint's detections
    parts = (n + DET_PER_MSG - 1) // DET_PER_MSG
    owner = np.repeat(np.arange(parts.shape[0]), parts)  # each record's endpoint
    part = np.arange(owner.shape[0]) - (np.cumsum(parts) - parts)[owner]  # its number among the endpoint's
    m = owner.shape[0]
    records["part"][:m] = part
    records["parts"][:m] = parts[owner]
    records["count"][:m] = np.minimum(DET_PER_MSG, n[owner] - DET_PER_MSG * part)


@kernel("sim_vehicles.protocol.kernels:pack_detections")
def pack_detections(records, endpoint, bounds, first, offsets, info):
    """Write one tick's detections into their CUAS_DETECTIONS ``records``: detection ``k`` of
    endpoint ``e = endpoint[k]`` is number ``j = k - bounds[e]`` of it, in record ``first[e] + j //
    DET_PER_MSG`` at ``j % DET_PER_MSG``."""
    j = np.arange(endpoint.shape[0]) - bounds[endpoint]
    row, col = first[endpoint] + j // DET_PER_MSG, j % DET_PER_MSG
    records["dx"][row, col] = offsets[:, 0]
    records["dy"][row, col] = offsets[:, 1]
    records["info"][row, col] = info


@kernel("sim_vehicles.protocol.kernels:unpack_detections")
def unpack_detections(records, parts):
    """One tick's CUAS_DETECTIONS ``records``, endpoint by endpoint (``parts[e]`` records each, in
    all ``len(records)``): the detections in order as ``offsets (K, 2) int16, info (K,) uint8``
    and the number of each endpoint's (a count beyond a message's room is read as the room)."""
    count = np.minimum(records["count"].astype(np.int64), DET_PER_MSG)
    used = np.arange(DET_PER_MSG)[None, :] < count[:, None]
    offsets = np.stack((records["dx"][used], records["dy"][used]), axis=1)
    endpoint = np.repeat(np.arange(parts.shape[0]), parts)
    return (
        offsets,
        records["info"][used],
        np.bincount(endpoint, weights=count, minlength=parts.shape[0]).astype(np.int64),
    )


def detection_records(tick: int, det: DetWire) -> tuple[np.ndarray, np.ndarray]:
    """Every CUAS_DETECTIONS payload of one tick as ``DET_DTYPE`` records, endpoint by endpoint
    (each endpoint's parts in order), and the number of parts of each endpoint."""
    b = np.asarray(det.bounds, dtype=np.int64)
    parts = (np.diff(b) + DET_PER_MSG - 1) // DET_PER_MSG
    first = np.cumsum(parts) - parts
    total = int(parts.sum())
    rec = np.zeros(total, dtype=DET_DTYPE)
    if total == 0:
        return rec, parts
    rec["tick"] = tick
    rec["res_mm"] = det.res_mm
    detection_heads(rec, b)
    pack_detections(
        rec,
        np.asarray(det.endpoint, dtype=np.int64),
        b,
        first,
        np.asarray(det.offsets, dtype=np.int16),
        np.asarray(det.info, dtype=np.uint8),
    )
    return rec, parts


def detections_from_payloads(payloads: list[bytes], counts_per_endpoint_parts: list[int]) -> tuple:
    """Inverse of ``detection_records`` for one tick: payloads in endpoint order, then the number
    of parts of each endpoint; returns (res_mm, offsets (K, 2) int16, info (K,), rows per endpoint)."""
    if not payloads:
        return (
            100,
            np.zeros((0, 2), dtype=np.int16),
            np.zeros(0, dtype=np.uint8),
            np.zeros(len(counts_per_endpoint_parts), dtype=np.int64),
        )
    rec = np.frombuffer(b"".join(payloads), dtype=DET_DTYPE)
    offsets, info, rows = unpack_detections(rec, np.asarray(counts_per_endpoint_parts, dtype=np.int64))
    return int(rec["res_mm"][0]), offsets, info, rows
