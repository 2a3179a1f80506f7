"""Compiled passes over a tick's values (numba): ``sim_vehicles.protocol.views``', ``detections``'
and ``batch``'s, the world's values to the wire and what the ground station builds of them.

They are in one file because they call each other: numba's cache checks only the file of the
function it loads, so a kernel must not call a compiled function of another file.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from sim_vehicles.protocol.records import DET_PER_MSG, AllyFields, BatchHeads, BatchLayout, ViewCodes, WorldValues

_jit = njit(cache=True, error_model="numpy")


@_jit
def _wrap(x):
    """``units.wrap``: an angle into [-pi, pi), the same operations."""
    return (x + math.pi) % (2.0 * math.pi) - math.pi


# -- the vehicles' side -----------------------------------------------------------------------


@_jit
def ally_telemetry(world):
    """Each ally's telemetry as float32 keeps it, ``cols (6, N)``, and its status flags."""
    pos, vel, heading, eo, bits = world.pos_m, world.vel_m_s, world.heading_rad, world.eo_rad, world.ally_bits
    n = pos.shape[0]
    cols = np.empty((6, n))
    flags = np.empty(n, dtype=np.uint8)
    for i in range(n):
        cols[0, i] = np.float64(np.float32(pos[i, 1]))
        cols[1, i] = np.float64(np.float32(pos[i, 0]))
        cols[2, i] = np.float64(np.float32(vel[i, 1]))
        cols[3, i] = np.float64(np.float32(vel[i, 0]))
        cols[4, i] = np.float64(np.float32(_wrap(math.pi / 2.0 - heading[i])))  # heading_to_yaw
        cols[5, i] = np.float64(np.float32(eo[i]))
        f = 0
        if world.functional[i]:
            f += bits[0] + bits[5]
            if world.radar_on[i]:
                f += bits[4]
        if world.radar_on[i]:
            f += bits[1]
        if world.emp_used[i]:
            f += bits[2]
        if world.gcs_controlled[i]:
            f += bits[3]
        flags[i] = f
    return cols, flags


@_jit
def quantise_detections(world, endpoint_pos):
    """Each detection's endpoint, int16 offset from the endpoint's wire position, info byte."""
    det_sensor, det_pos = world.det_sensor, world.det_pos_m
    n_gr = world.gr_pos_m.shape[0]
    scale = 1000.0 / world.res_mm
    k = det_sensor.shape[0]
    endpoint = np.empty(k, dtype=np.int64)
    offsets = np.empty((k, 2), dtype=np.int16)
    info = np.empty(k, dtype=np.uint8)
    for q in range(k):
        s = det_sensor[q]
        if s < n_gr:
            e, slot = s, 0
        else:
            e, slot = n_gr + world.sensor_owner[s], world.sensor_kind[s] - 1
        endpoint[q] = e
        for c in range(2):
            v = np.rint((det_pos[q, c] - endpoint_pos[e, c]) * scale)
            offsets[q, c] = np.int16(min(max(v, -32767.0), 32767.0))
        info[q] = np.uint8(((world.det_payload[q] + 1) << 4 | slot) & 0xFF)
    return endpoint, offsets, info


@_jit
def wire_values(world):
    """``ally_telemetry``, every endpoint's wire position, ``quantise_detections``."""
    gr_pos = world.gr_pos_m
    n, n_gr = world.pos_m.shape[0], gr_pos.shape[0]
    cols, flags = ally_telemetry(world)
    spos = np.empty((n_gr + n, 2))
    for g in range(n_gr):
        spos[g, 0], spos[g, 1] = np.float64(np.float32(gr_pos[g, 0])), np.float64(np.float32(gr_pos[g, 1]))
    for i in range(n):
        spos[n_gr + i, 0], spos[n_gr + i, 1] = cols[1, i], cols[0, i]
    endpoint, offsets, info = quantise_detections(world, spos)
    return cols, flags, spos, endpoint, offsets, info


# -- the ground station's side ----------------------------------------------------------------


@_jit
def allies_view(north, east, vn, ve, yaw, flags, bits):
    """The allies' local position, velocity, heading and status flags (3, N)."""
    n = north.shape[0]
    pos, vel = np.empty((n, 2)), np.empty((n, 2))
    heading = np.empty(n)
    status = np.empty((3, n), dtype=np.bool_)
    for i in range(n):
        pos[i, 0], pos[i, 1] = east[i], north[i]
        vel[i, 0], vel[i, 1] = ve[i], vn[i]
        heading[i] = _wrap(math.pi / 2.0 - yaw[i])  # yaw_to_heading
        for k in range(3):
            status[k, i] = (flags[i] & bits[k]) > 0
    return pos, vel, heading, status


@_jit
def scan_layout(bounds, flags, slot_bits, slot_codes, gr_active, gr_code, n_gr):
    """The scans of a tick: ``owner, lo, hi, code`` per scan, ``ally, slot`` of the allies'."""
    n, n_slots = flags.shape[0], slot_bits.shape[0]
    m = 0
    for g in range(n_gr):
        m += 1 if gr_active[g] else 0
    k_gr = m
    for i in range(n):
        for s in range(n_slots):
            if flags[i] & slot_bits[s]:
                m += 1
    owner, lo, hi, code = np.empty(m, np.int64), np.empty(m, np.int64), np.empty(m, np.int64), np.empty(m, np.int64)
    ally, slot = np.empty(m - k_gr, np.int64), np.empty(m - k_gr, np.int64)
    q = 0
    for g in range(n_gr):
        if gr_active[g]:
            owner[q], lo[q], hi[q], code[q] = g, bounds[4 * g], bounds[4 * g + 4], gr_code
            q += 1
    for i in range(n):
        for s in range(n_slots):
            if flags[i] & slot_bits[s]:
                e = n_gr + i
                owner[q], lo[q], hi[q], code[q] = e, bounds[4 * e + s], bounds[4 * e + s + 1], slot_codes[s]
                ally[q - k_gr], slot[q - k_gr] = i, s
                q += 1
    return owner, lo, hi, code, ally, slot


@_jit
def scan_detections(lo, hi, endpoint, offsets, info, endpoint_pos, scale):
    """The detections of each scan in the local frame and their payloads: ``pos, payload``."""
    total = 0
    for s in range(lo.shape[0]):
        total += hi[s] - lo[s]
    pos = np.empty((total, 2))
    payload = np.empty(total, dtype=np.int64)
    k = 0
    for s in range(lo.shape[0]):
        for r in range(lo[s], hi[s]):
            e = endpoint[r]
            pos[k, 0] = endpoint_pos[e, 0] + np.float64(offsets[r, 0]) * scale
            pos[k, 1] = endpoint_pos[e, 1] + np.float64(offsets[r, 1]) * scale
            payload[k] = (np.int64(info[r]) >> 4) - 1
            k += 1
    return pos, payload


# -- CUAS_DETECTIONS records ----------------------------------------------------------------------


@_jit
def detection_heads(records, bounds):
    """Each record's ``part``, ``parts`` and ``count``, endpoint by endpoint."""
    r = 0
    for e in range(bounds.shape[0] - 1):
        n = bounds[e + 1] - bounds[e]
        m = (n + DET_PER_MSG - 1) // DET_PER_MSG
        for j in range(m):
            records[r].part = j
            records[r].parts = m
            records[r].count = min(DET_PER_MSG, n - DET_PER_MSG * j)
            r += 1


@_jit
def pack_detections(records, endpoint, bounds, first, offsets, info):
    """Detection ``k`` into record ``first[e] + j // DET_PER_MSG`` at ``j % DET_PER_MSG``."""
    for k in range(endpoint.shape[0]):
        e = endpoint[k]
        j = k - bounds[e]
        rec = records[first[e] + j // DET_PER_MSG]
        col = j % DET_PER_MSG
        rec.dx[col] = offsets[k, 0]
        rec.dy[col] = offsets[k, 1]
        rec.info[col] = info[k]


@_jit
def unpack_detections(records, parts):
    """The detections of the records in order: ``offsets (K, 2), info (K,)``, and each endpoint's number."""
    m = records.shape[0]
    total = 0
    for r in range(m):
        total += min(records[r].count, DET_PER_MSG)
    offsets = np.empty((total, 2), dtype=np.int16)
    out_info = np.empty(total, dtype=np.uint8)
    rows = np.zeros(parts.shape[0], dtype=np.int64)
    k = 0
    r = 0
    for e in range(parts.shape[0]):
        for _ in range(parts[e]):
            rec = records[r]
            c = min(rec.count, DET_PER_MSG)
            for j in range(c):
                offsets[k, 0] = rec.dx[j]
                offsets[k, 1] = rec.dy[j]
                out_info[k] = rec.info[j]
                k += 1
            rows[e] += c
            r += 1
    return offsets, out_info, rows


# -- the two links' views ---------------------------------------------------------------------------


@_jit
def _scans(key, flags, codes, gr_active, endpoint, offsets, info, spos, res_mm):
    """The scans from the detections' sorted ``key``: ``sensor_pos, lens, codes, det_pos, payload,
    owner, ally, slot``."""
    b = np.searchsorted(key, np.arange(spos.shape[0] * 4 + 1))
    owner, lo, hi, scan_codes, ally, slot = scan_layout(
        b, flags, codes.slot_bits, codes.slot_codes, gr_active, codes.gr_code, spos.shape[0] - flags.shape[0]
    )
    fpos, payload = scan_detections(lo, hi, endpoint, offsets, info, spos, res_mm / 1000.0)
    owner_pos = np.empty((owner.shape[0], 2))
    for s in range(owner.shape[0]):
        owner_pos[s, 0], owner_pos[s, 1] = spos[owner[s], 0], spos[owner[s], 1]
    return owner_pos, hi - lo, scan_codes, fpos, payload, owner, ally, slot


@_jit
def inproc_view(world, gr_active, codes):
    """``wire_values`` then the ground station's view of them, in one call."""
    cols, flags, spos, endpoint, offsets, info = wire_values(world)
    vpos, vvel, vheading, status = allies_view(cols[0], cols[1], cols[2], cols[3], cols[4], flags, codes.status_bits)
    key = np.empty(endpoint.shape[0], dtype=np.int64)
    for q in range(endpoint.shape[0]):
        key[q] = endpoint[q] * 4 + (np.int64(info[q]) & 0x0F)
    owner_pos, lens, scan_codes, fpos, payload, owner, ally, slot = _scans(
        key, flags, codes, gr_active, endpoint, offsets, info, spos, world.res_mm
    )
    return vpos, vvel, vheading, cols[5].copy(), status, owner_pos, lens, scan_codes, fpos, payload, owner, ally, slot


@_jit
def wire_view(telemetry, gr_pos, gr_active, detections, parts, res_mm, codes):
    """The ground station's view from the filed payloads; False first for slots out of order."""
    t = telemetry
    n, n_gr = t.north_m.shape[0], gr_pos.shape[0]
    cols = np.empty((6, n))
    for i in range(n):
        cols[0, i], cols[1, i], cols[2, i] = np.float64(t.north_m[i]), np.float64(t.east_m[i]), np.float64(t.vn_m_s[i])
        cols[3, i], cols[4, i], cols[5, i] = np.float64(t.ve_m_s[i]), np.float64(t.yaw_rad[i]), np.float64(t.eo_rad[i])
    offsets, info, counts = unpack_detections(detections, parts)
    k = offsets.shape[0]
    endpoint = np.empty(k, dtype=np.int64)
    key = np.empty(k, dtype=np.int64)
    q = 0
    ordered = True
    for e in range(counts.shape[0]):
        for _ in range(counts[e]):
            endpoint[q] = e
            key[q] = e * 4 + (np.int64(info[q]) & 0x0F)
            if q and key[q] < key[q - 1]:
                ordered = False
            q += 1
    vpos, vvel, vheading, status = allies_view(cols[0], cols[1], cols[2], cols[3], cols[4], t.flags, codes.status_bits)
    if not ordered:
        z, zi = np.zeros((0, 2)), np.zeros(0, dtype=np.int64)
        return False, vpos, vvel, vheading, cols[5].copy(), status, z, zi, zi, z, zi, zi, zi, zi
    spos = np.empty((n_gr + n, 2))
    for g in range(n_gr):
        spos[g, 0], spos[g, 1] = gr_pos[g, 0], gr_pos[g, 1]
    for i in range(n):
        spos[n_gr + i, 0], spos[n_gr + i, 1] = vpos[i, 0], vpos[i, 1]
    owner_pos, lens, scan_codes, fpos, payload, owner, ally, slot = _scans(
        key, t.flags, codes, gr_active, endpoint, offsets, info, spos, res_mm
    )
    return (
        True,
        vpos,
        vvel,
        vheading,
        cols[5].copy(),
        status,
        owner_pos,
        lens,
        scan_codes,
        fpos,
        payload,
        owner,
        ally,
        slot,
    )


# -- the swarm's batch --------------------------------------------------------------------------------


@_jit
def _put(buf, o, src, n):
    for j in range(n):
        buf[o + j] = src[j]


@_jit
def tick_payloads(world, heads, layout):
    """A tick's batch: every payload in wire order, written at the dialect's field offsets
    (``layout.at[b, f]``), and the packets endpoint by endpoint: ``payload, endpoint, msgid,
    pstart, psize``."""
    size, at, ids = layout.size, layout.at, layout.ids
    tick, t_ms, res_mm = heads.tick, heads.time_boot_ms, world.res_mm
    gr_pos = world.gr_pos_m
    n, n_gr = world.pos_m.shape[0], gr_pos.shape[0]
    n_ep = n_gr + n
    cols, flags, spos, endpoint_d, offsets, info = wire_values(world)
    # each endpoint's detections (the world's come sorted by sensor, so by endpoint) and parts
    bounds = np.zeros(n_ep + 1, dtype=np.int64)
    for q in range(endpoint_d.shape[0]):
        bounds[endpoint_d[q] + 1] += 1
    parts = np.empty(n_ep, dtype=np.int64)
    first = np.empty(n_ep, dtype=np.int64)
    total = 0
    for e in range(n_ep):
        c = bounds[e + 1]
        bounds[e + 1] = bounds[e] + c
        parts[e] = (c + DET_PER_MSG - 1) // DET_PER_MSG
        first[e] = total
        total += parts[e]
    # the blocks: radars' heads, the allies' three, the detections
    base = np.empty(5, dtype=np.int64)
    base[0] = 0
    base[1] = n_gr * size[0]
    base[2] = base[1] + n * size[1]
    base[3] = base[2] + n * size[2]
    base[4] = base[3] + n * size[3]
    payload = np.zeros(base[4] + total * size[4], dtype=np.uint8)
    scratch = np.zeros(8, dtype=np.uint8)
    s_f4, s_f8 = scratch.view(np.float32), scratch.view(np.float64)
    s_u4, s_u2, s_i2 = scratch.view(np.uint32), scratch.view(np.uint16), scratch.view(np.int16)
    for g in range(n_gr):
        o = base[0] + g * size[0]
        s_u4[0] = tick
        _put(payload, o + at[0, 0], scratch, 4)
        s_f4[0] = gr_pos[g, 0]
        _put(payload, o + at[0, 1], scratch, 4)
        s_f4[0] = gr_pos[g, 1]
        _put(payload, o + at[0, 2], scratch, 4)
        s_f4[0] = heads.gr_heading_rad[g]
        _put(payload, o + at[0, 3], scratch, 4)
        payload[o + at[0, 4]] = 1 if heads.gr_active[g] else 0
        payload[o + at[0, 5]] = parts[g]
    for i in range(n):
        o = base[1] + i * size[1]  # LOCAL_POSITION_NED
        s_u4[0] = t_ms
        _put(payload, o + at[1, 0], scratch, 4)
        for f, v in ((1, cols[0, i]), (2, cols[1, i]), (3, heads.z_m), (4, cols[2, i]), (5, cols[3, i])):
            s_f4[0] = v
            _put(payload, o + at[1, f], scratch, 4)
        o = base[2] + i * size[2]  # ATTITUDE
        s_u4[0] = t_ms
        _put(payload, o + at[2, 0], scratch, 4)
        s_f4[0] = cols[4, i]
        _put(payload, o + at[2, 1], scratch, 4)
        o = base[3] + i * size[3]  # CUAS_ALLY_STATE
        s_u4[0] = tick
        _put(payload, o + at[3, 0], scratch, 4)
        s_f4[0] = cols[5, i]
        _put(payload, o + at[3, 1], scratch, 4)
        s_f8[0] = heads.ally_rewards[i]
        _put(payload, o + at[3, 2], scratch, 8)
        payload[o + at[3, 3]] = flags[i]
        payload[o + at[3, 4]] = parts[n_gr + i]
    for e in range(n_ep):  # CUAS_DETECTIONS: the heads of each endpoint's parts
        c = bounds[e + 1] - bounds[e]
        for j in range(parts[e]):
            o = base[4] + (first[e] + j) * size[4]
            s_u4[0] = tick
            _put(payload, o + at[4, 0], scratch, 4)
            s_u2[0] = res_mm
            _put(payload, o + at[4, 1], scratch, 2)
            payload[o + at[4, 4]] = j
            payload[o + at[4, 5]] = parts[e]
            payload[o + at[4, 6]] = min(DET_PER_MSG, c - DET_PER_MSG * j)
    for q in range(endpoint_d.shape[0]):  # and their rows
        e = endpoint_d[q]
        j = q - bounds[e]
        o = base[4] + (first[e] + j // DET_PER_MSG) * size[4]
        col = j % DET_PER_MSG
        s_i2[0] = offsets[q, 0]
        _put(payload, o + at[4, 2] + 2 * col, scratch, 2)
        s_i2[0] = offsets[q, 1]
        _put(payload, o + at[4, 3] + 2 * col, scratch, 2)
        payload[o + at[4, 7] + col] = info[q]
    # the packets, endpoint by endpoint: the head messages, then the detection parts
    m = n_gr + 3 * n + total
    endpoint, msgid = np.empty(m, dtype=np.int64), np.empty(m, dtype=np.int64)
    pstart, psize = np.empty(m, dtype=np.int64), np.empty(m, dtype=np.int64)
    k = 0
    for e in range(n_ep):
        if e < n_gr:
            lo, hi, row = 0, 1, e
        else:
            lo, hi, row = 1, 4, e - n_gr
        for b in range(lo, hi):
            endpoint[k], msgid[k], pstart[k], psize[k] = e, ids[b], base[b] + row * size[b], size[b]
            k += 1
        for j in range(parts[e]):
            endpoint[k], msgid[k], pstart[k], psize[k] = e, ids[4], base[4] + (first[e] + j) * size[4], size[4]
            k += 1
    return payload, endpoint, msgid, pstart, psize


# -- entries: the NamedTuple arguments as plain tuples (``kernels.__init__``'s wrappers), rebuilt here -------


@_jit
def enter_ally_telemetry(world):
    return ally_telemetry(WorldValues(*world))


@_jit
def enter_quantise_detections(world, endpoint_pos):
    return quantise_detections(WorldValues(*world), endpoint_pos)


@_jit
def enter_wire_values(world):
    return wire_values(WorldValues(*world))


@_jit
def enter_inproc_view(world, gr_active, codes):
    return inproc_view(WorldValues(*world), gr_active, ViewCodes(*codes))


@_jit
def enter_wire_view(telemetry, gr_pos, gr_active, detections, parts, res_mm, codes):
    return wire_view(AllyFields(*telemetry), gr_pos, gr_active, detections, parts, res_mm, ViewCodes(*codes))


@_jit
def enter_tick_payloads(world, heads, layout):
    return tick_payloads(WorldValues(*world), BatchHeads(*heads), BatchLayout(*layout))
