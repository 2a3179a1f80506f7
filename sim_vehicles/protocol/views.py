"""A tick's values on both sides of the wire: the world's as the vehicles send them, and the
ground station's view of the allies and of the scans built from what arrived.

The vehicles' side (``wire_values``): each ally's telemetry as float32 keeps it (NED position
and velocity, the yaw, the EO angle) with its status bits, every endpoint's wire position (the
ground radars', then the allies'), the detections quantised against them. The ground station's
side (``allies_view``, ``scan_layout``, ``scan_detections``): the telemetry back in the local
frame, the status bits as flags, and the scans of the tick, every active ground radar, then
each ally's active sensor slots. ``inproc_view`` is the two in one pass (the in-process link),
``wire_view`` the second from the filed payloads (the MAVLink link). Compiled by
``sim_vehicles.protocol.kernels.tick``; ``CUAS_KERNELS=0`` runs these.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim_vehicles.compiled import kernel
from sim_vehicles.geometry import columns
from sim_vehicles.protocol.detections import info_slot, quantise_detections, scan_detections, unpack_detections
from sim_vehicles.protocol.records import AllyFields, ViewCodes, WorldValues
from sim_vehicles.protocol.units import f32, heading_to_yaw, yaw_to_heading


@dataclass
class AllyWire:
    """The per-tick ally telemetry exactly as it crosses the wire (NED, float32-rounded)."""

    north_m: np.ndarray
    east_m: np.ndarray
    vn_m_s: np.ndarray
    ve_m_s: np.ndarray
    yaw_rad: np.ndarray
    eo_rad: np.ndarray
    reward: np.ndarray  # double on the wire
    flags: np.ndarray  # uint8

    def rows(self) -> tuple[list, ...]:
        """The columns as Python lists (what ``struct`` packs fastest)."""
        return (
            self.north_m.tolist(),
            self.east_m.tolist(),
            self.vn_m_s.tolist(),
            self.ve_m_s.tolist(),
            self.yaw_rad.tolist(),
            self.eo_rad.tolist(),
            self.reward.tolist(),
            self.flags.tolist(),
        )


def wire_pos_local(w: AllyWire) -> np.ndarray:
    """(N, 2) local x east, y north of the wire's NED position."""
    return columns(w.east_m, w.north_m)


def wire_vel_local(w: AllyWire) -> np.ndarray:
    return columns(w.ve_m_s, w.vn_m_s)


# -- the vehicles' side -------------------------------------------------------------------------


@kernel("sim_vehicles.protocol.kernels:ally_telemetry")
def ally_telemetry(world: WorldValues):
    """Each ally's telemetry as float32 keeps it, rows ``north, east, vn, ve, yaw, eo`` of a
    (6, N) array (the yaw ``heading_to_yaw``), and its status flags (``world.ally_bits``:
    functional, radar on, EMP used, GCS controlled, radar active = functional with the radar on,
    EO and RF active = functional)."""
    w = world
    cols = np.stack(
        (
            f32(w.pos_m[:, 1]),
            f32(w.pos_m[:, 0]),
            f32(w.vel_m_s[:, 1]),
            f32(w.vel_m_s[:, 0]),
            f32(heading_to_yaw(w.heading_rad)),
            f32(w.eo_rad),
        )
    )
    functional, radar_on = np.asarray(w.functional, dtype=bool), np.asarray(w.radar_on, dtype=bool)
    bits = w.ally_bits
    flags = (
        functional * (bits[0] + bits[5])
        + (functional & radar_on) * bits[4]
        + radar_on * bits[1]
        + np.asarray(w.emp_used, dtype=bool) * bits[2]
        + np.asarray(w.gcs_controlled, dtype=bool) * bits[3]
    )
    return cols.reshape(6, -1), flags.astype(np.uint8)


@kernel("sim_vehicles.protocol.kernels:wire_values")
def wire_values(world: WorldValues):
    """``vehicles.world_wire``'s values: ``ally_telemetry``, every endpoint's wire position (the
    ground radars' as float32 keeps them, then the allies' east and north) and
    ``quantise_detections`` against them. Returns ``cols (6, N), flags, endpoint_pos, endpoint,
    offsets, info``."""
    cols, flags = ally_telemetry(world)
    endpoint_pos = np.concatenate((f32(world.gr_pos_m).reshape(-1, 2), np.stack((cols[1], cols[0]), axis=1)))
    endpoint, offsets, info = quantise_detections(world, endpoint_pos)
    return cols, flags, endpoint_pos, endpoint, offsets, info


# -- the ground station's side ------------------------------------------------------------------


@kernel("sim_vehicles.protocol.kernels:allies_view")
def allies_view(north, east, vn, ve, yaw, flags, bits):
    """The ground station's view of the allies' telemetry: position and velocity in the local
    frame (x east, y north), the heading ``yaw_to_heading(yaw)``, and the status bits ``bits``
    (functional, radar on, EMP used) as flags. Returns ``pos, vel, heading, status (3, N)``."""
    pos = np.stack((east, north), axis=1).astype(np.float64)
    vel = np.stack((ve, vn), axis=1).astype(np.float64)
    status = (flags[None, :] & bits[:3, None]) > 0
    return pos, vel, yaw_to_heading(yaw), status


@kernel("sim_vehicles.protocol.kernels:scan_layout")
def scan_layout(bounds, flags, slot_bits, slot_codes, gr_active, gr_code, n_gr):
    """The scans of a tick: every active ground radar, then each ally's active slots (the
    ``slot_bits`` set in its flags) in slot order; ``bounds[4 e + s]`` is the first detection row
    of endpoint ``e``'s slot ``s`` (a ground radar has one scan over its four). Returns per scan
    ``owner`` (its endpoint), ``lo, hi`` (its rows), ``code`` (its kind), and ``ally, slot`` of
    the allies' scans."""
    ground = np.flatnonzero(np.asarray(gr_active[:n_gr], dtype=bool))
    ally, slot = np.nonzero((flags[:, None] & slot_bits[None, :]) > 0)
    ally_slot = 4 * (n_gr + ally) + slot
    owner = np.concatenate((ground, n_gr + ally))
    lo = np.concatenate((bounds[4 * ground], bounds[ally_slot]))
    hi = np.concatenate((bounds[4 * ground + 4], bounds[ally_slot + 1]))
    code = np.concatenate((np.full(ground.shape[0], gr_code, dtype=np.int64), slot_codes[slot]))
    return owner, lo, hi, code, ally, slot


def _scans(key, flags, codes: ViewCodes, gr_active, endpoint, offsets, info, endpoint_pos, res_mm):
    """The scans from the detections' sorted ``key`` (endpoint * 4 + slot): each endpoint's slots'
    rows (a search), ``scan_layout``, ``scan_detections``, each scan's sensor position. Returns
    ``sensor_pos, lens, codes, det_pos, payload, owner, ally, slot``."""
    n_endpoints = endpoint_pos.shape[0]
    bounds = np.searchsorted(key, np.arange(n_endpoints * 4 + 1))
    owner, lo, hi, scan_codes, ally, slot = scan_layout(
        bounds, flags, codes.slot_bits, codes.slot_codes, gr_active, codes.gr_code, n_endpoints - flags.shape[0]
    )
    det_pos, payload = scan_detections(lo, hi, endpoint, offsets, info, endpoint_pos, res_mm / 1000.0)
    return endpoint_pos[owner], hi - lo, scan_codes, det_pos, payload, owner, ally, slot


@kernel("sim_vehicles.protocol.kernels:inproc_view")
def inproc_view(world: WorldValues, gr_active, codes: ViewCodes):
    """The in-process link's tick: ``wire_values``, then what the ground station builds of them
    (``tick_data_from_wire``): ``allies_view``, and the scans (the world's detections come sorted
    by sensor, so by endpoint and slot). Returns the view's ``pos, vel, heading, eo, status (3,
    N)`` and the scans' ``sensor_pos, lens, codes, det_pos, payload, owner, ally, slot``."""
    cols, flags, endpoint_pos, endpoint, offsets, info = wire_values(world)
    pos, vel, heading, status = allies_view(cols[0], cols[1], cols[2], cols[3], cols[4], flags, codes.status_bits)
    key = endpoint * 4 + info_slot(info)
    scans = _scans(key, flags, codes, gr_active, endpoint, offsets, info, endpoint_pos, world.res_mm)
    return (pos, vel, heading, cols[5].copy(), status, *scans)


@kernel("sim_vehicles.protocol.kernels:wire_view")
def wire_view(telemetry: AllyFields, gr_pos, gr_active, detections, parts, res_mm, codes: ViewCodes):
    """The MAVLink link's tick from its filed payloads (``tick_data_from_wire``'s values): the
    telemetry as float64, the CUAS_DETECTIONS ``detections`` records unpacked (``parts[e]`` of
    endpoint ``e``), ``allies_view`` and the scans. The first value is False, and no scans are
    computed, when the detections' slots are out of order within an endpoint (only a third party
    sends that: the caller's search defines the answer then); the rest is ``inproc_view``'s."""
    north, east, vn, ve, yaw, eo = (np.asarray(c, dtype=np.float64) for c in telemetry[:6])
    offsets, info, counts = unpack_detections(detections, parts)
    endpoint = np.repeat(np.arange(counts.shape[0]), counts)
    key = endpoint * 4 + info_slot(info)
    pos, vel, heading, status = allies_view(north, east, vn, ve, yaw, telemetry.flags, codes.status_bits)
    if np.any(key[1:] < key[:-1]):
        none, no_rows = np.zeros((0, 2)), np.zeros(0, dtype=np.int64)
        return (
            False,
            pos,
            vel,
            heading,
            eo.copy(),
            status,
            none,
            no_rows,
            no_rows,
            none,
            no_rows,
            no_rows,
            no_rows,
            no_rows,
        )
    endpoint_pos = np.concatenate((np.asarray(gr_pos, dtype=np.float64).reshape(-1, 2), pos))
    scans = _scans(key, telemetry.flags, codes, gr_active, endpoint, offsets, info, endpoint_pos, res_mm)
    return (True, pos, vel, heading, eo.copy(), status, *scans)
