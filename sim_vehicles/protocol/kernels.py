"""Compiled loops of MAVLink 2 framing (numba, compiled once, cached on disk).

A lockstep tick of ``overloaded`` is ~250 packets from the swarm and ~100 from the ground
station; framed one by one in Python (a ``struct`` call, two CRC calls, a few slices and
concatenations each) that was 3-4 ms a tick for the swarm. These loops frame all of a tick's
packets in one call, with the same bytes as ``codec.Framer.frame`` packet by packet (the tests
compare them byte for byte). Only integer operations.

The ground station's link reads a tick's ~60 datagrams in one call too (``scan_datagrams``,
``gather_payloads``). Per datagram, a compiled scan was no faster than ``codec.Framer.parse``
(``struct`` and ``fastcrc``: 14.5 against 13.7 us for a two-packet datagram) once the call's
numpy and dispatch overheads were paid; it pays when all of a large burst's datagrams go in one
call, which is how the link and the swarm use it (``codec.scan_burst``; small bursts go through
``parse``).

- ``frame_packets``: unsigned MAVLink 2 packets (header, payload cut of its trailing zeros, CRC
  with the message's CRC extra) from payloads laid out in one buffer, each endpoint's sequence
  numbers advanced in packet order;
- ``datagrams``: consecutive packets of one endpoint grouped into datagrams of at most
  ``max_size`` bytes (a packet larger than that goes alone), as ``codec.Framer``'s callers do;
- ``frame_datagrams``: the two in one call, what ``codec.frame_batch`` uses;
- ``scan_datagrams``: the packets of many datagrams that pass framing and CRC, with the
  resynchronisation rules of ``Framer.parse``; signatures are the caller's;
- ``gather_payloads``: those packets' payloads as fixed-size rows, zero-padded;
- ``sort_burst``: the packets of a burst grouped by message for the link's bulk filing, with
  their payloads as rows and their ticks.

``python -m sim_vehicles.protocol.kernels`` compiles them (``make kernels`` does).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from sim_vehicles.protocol.records import DET_DTYPE, DET_PER_MSG

_jit = njit(cache=True, error_model="numpy")


def _x25(x: int) -> int:
    """What the X.25 step adds for ``(byte ^ crc) & 0xFF == x``: ``crc_accumulate`` of pymavlink
    is ``crc = (crc >> 8) ^ _x25((byte ^ crc) & 0xFF)``."""
    tmp = (x ^ (x << 4)) & 0xFF
    return ((tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF


_CRC_TABLE = np.array([_x25(x) for x in range(256)], dtype=np.int64)


@_jit
def crc_accumulate(buf, lo, hi, crc):
    """MAVLink's CRC-16/MCRF4XX of ``buf[lo:hi]`` continued from ``crc`` (one table lookup a byte)."""
    table = _CRC_TABLE
    for k in range(lo, hi):
        crc = (crc >> 8) ^ table[(buf[k] ^ crc) & 0xFF]
    return crc


@_jit
def _crc_byte(b, crc):
    """One byte into MAVLink's CRC (the X.25 step)."""
    return (crc >> 8) ^ _CRC_TABLE[(b ^ crc) & 0xFF]


@_jit
def frame_packets(payload, pstart, psize, msgid, crc_extra, endpoint, sysid, compid, seq, out, ostart):
    """Frame packet ``k`` from ``payload[pstart[k]:pstart[k] + psize[k]]`` (wire order, untrimmed)
    into ``out[ostart[k]:ostart[k + 1]]``; it is sent by endpoint ``endpoint[k]``, whose
    ``sysid``, ``compid`` and next sequence number ``seq`` (advanced in place) are per endpoint.
    ``out`` needs ``sum(psize) + 12 * len(psize)`` bytes; returns the bytes used."""
    o = 0
    for k in range(pstart.shape[0]):
        lo = pstart[k]
        n = psize[k]
        while n > 1 and payload[lo + n - 1] == 0:
            n -= 1
        e = endpoint[k]
        mid = msgid[k]
        ostart[k] = o
        out[o] = 0xFD
        out[o + 1] = n
        out[o + 2] = 0
        out[o + 3] = 0
        out[o + 4] = seq[e]
        seq[e] = (seq[e] + 1) & 0xFF
        out[o + 5] = sysid[e]
        out[o + 6] = compid[e]
        out[o + 7] = mid & 0xFF
        out[o + 8] = (mid >> 8) & 0xFF
        out[o + 9] = (mid >> 16) & 0xFF
        for j in range(n):
            out[o + 10 + j] = payload[lo + j]
        crc = crc_accumulate(out, o + 1, o + 10 + n, 0xFFFF)
        crc = _crc_byte(crc_extra[k], crc)
        out[o + 10 + n] = crc & 0xFF
        out[o + 11 + n] = crc >> 8
        o += 12 + n
    ostart[pstart.shape[0]] = o
    return o


@_jit
def datagrams(ostart, endpoint, max_size):
    """Group consecutive packets of one endpoint into datagrams of at most ``max_size`` bytes:
    ``(lo, hi, endpoint)`` byte ranges per datagram."""
    n = endpoint.shape[0]
    lo = np.empty(n, dtype=np.int64)
    hi = np.empty(n, dtype=np.int64)
    ep = np.empty(n, dtype=np.int64)
    m = 0
    k = 0
    while k < n:
        start = ostart[k]
        e = endpoint[k]
        k += 1
        while k < n and endpoint[k] == e and ostart[k + 1] - start <= max_size:
            k += 1
        lo[m] = start
        hi[m] = ostart[k]
        ep[m] = e
        m += 1
    return lo[:m], hi[:m], ep[:m]


@_jit
def frame_datagrams(payload, pstart, psize, msgid, crc_table, endpoint, group, senders, max_size):
    """``frame_packets`` then ``datagrams`` (grouped by ``group``) in one call, for
    ``codec.frame_batch``: the CRC extra of each packet looked up in ``crc_table`` by its message
    id (an id outside the table or the dialect is a ValueError), the senders as rows ``(next
    sequence number, sysid, compid)`` (the sequence numbers advanced in place). Returns the
    framed bytes, the packet bounds and the datagrams as rows ``(lo, hi, group)``."""
    n = pstart.shape[0]
    total = 12 * n
    crc_extra = np.empty(n, dtype=np.int64)
    for k in range(n):
        total += psize[k]
        mid = msgid[k]
        if mid < 0 or mid >= crc_table.shape[0] or crc_table[mid] < 0:
            raise ValueError("frame_datagrams: a message id outside the dialect")
        crc_extra[k] = crc_table[mid]
    out = np.empty(total, dtype=np.uint8)
    ostart = np.empty(n + 1, dtype=np.int64)
    seq = senders[:, 0].copy()
    used = frame_packets(payload, pstart, psize, msgid, crc_extra, endpoint, senders[:, 1].copy(),
                         senders[:, 2].copy(), seq, out, ostart)
    senders[:, 0] = seq
    lo, hi, ep = datagrams(ostart, group, max_size)
    dg = np.empty((lo.shape[0], 3), dtype=np.int64)
    dg[:, 0] = lo
    dg[:, 1] = hi
    dg[:, 2] = ep
    return out[:used], ostart, dg


@_jit
def scan_datagrams(buf, bounds, crc_extra):
    """The packets that pass framing and CRC in each datagram ``buf[bounds[d]:bounds[d + 1]]``
    (a packet never spans two), with the rules of ``codec.Framer.parse``: a bad start byte skips
    to the next 0xFD, a bad length, a message not in the dialect (``crc_extra[msgid] < 0``) or a
    bad CRC skips one byte. Returns ``start, plen, msgid, sysid, compid, signed, dgram`` per
    packet and the bad packets of each datagram."""
    n_d = bounds.shape[0] - 1
    cap = (bounds[n_d] - bounds[0]) // 12 + 1
    start = np.empty(cap, dtype=np.int64)
    plen = np.empty(cap, dtype=np.int64)
    msgid = np.empty(cap, dtype=np.int64)
    sysid = np.empty(cap, dtype=np.int64)
    compid = np.empty(cap, dtype=np.int64)
    signed = np.empty(cap, dtype=np.bool_)
    dgram = np.empty(cap, dtype=np.int64)
    bad = np.zeros(n_d, dtype=np.int64)
    c = 0
    for d in range(n_d):
        i = bounds[d]
        n = bounds[d + 1]
        while i < n:
            if buf[i] != 0xFD:
                bad[d] += 1
                j = i + 1
                while j < n and buf[j] != 0xFD:
                    j += 1
                if j >= n:
                    break
                i = j
                continue
            if i + 12 > n:
                bad[d] += 1
                break
            p = np.int64(buf[i + 1])
            flags = np.int64(buf[i + 2])
            sig = flags & 1
            total = 12 + p + (13 if sig else 0)
            if (flags & 0xFE) != 0 or i + total > n:
                bad[d] += 1
                i += 1
                continue
            mid = np.int64(buf[i + 7]) | np.int64(buf[i + 8]) << 8 | np.int64(buf[i + 9]) << 16
            extra = crc_extra[mid] if mid < crc_extra.shape[0] else -1
            if extra < 0:
                bad[d] += 1
                i += 1
                continue
            crc = _crc_byte(extra, crc_accumulate(buf, i + 1, i + 10 + p, 0xFFFF))
            if crc != (np.int64(buf[i + 10 + p]) | np.int64(buf[i + 11 + p]) << 8):
                bad[d] += 1
                i += 1
                continue
            start[c] = i
            plen[c] = p
            msgid[c] = mid
            sysid[c] = buf[i + 5]
            compid[c] = buf[i + 6]
            signed[c] = sig == 1
            dgram[c] = d
            c += 1
            i += total
    return start[:c], plen[:c], msgid[:c], sysid[:c], compid[:c], signed[:c], dgram[:c], bad


@_jit
def gather_payloads(buf, start, plen, size):
    """The payloads of packets at ``start`` as rows of ``size`` bytes (MAVLink 2 truncation
    undone: zero-padded; longer payloads cut to ``size``)."""
    out = np.zeros((start.shape[0], size), dtype=np.uint8)
    for k in range(start.shape[0]):
        m = min(plen[k], size)
        at = start[k] + 10
        for j in range(m):
            out[k, j] = buf[at + j]
    return out


@_jit
def own_commands(buf, start, plen, msgid, ok, dgram, dgram_kind, dgram_sysid, ids, kinds, target_at):
    """For each packet of a burst (``ok``: passed the checks), ``c + 1`` when it is message
    ``ids[c]``, came in a datagram to an endpoint of kind ``kinds[c]`` and targets that endpoint
    (its ``target_system`` byte, at ``target_at[c]`` of the payload and 0 past a truncated end,
    is 0 or the endpoint's sysid); else 0."""
    code = np.zeros(start.shape[0], dtype=np.int64)
    for j in range(start.shape[0]):
        if not ok[j]:
            continue
        d = dgram[j]
        for c in range(ids.shape[0]):
            if msgid[j] == ids[c] and dgram_kind[d] == kinds[c]:
                t = buf[start[j] + 10 + target_at[c]] if target_at[c] < plen[j] else 0
                if t == 0 or t == dgram_sysid[d]:
                    code[j] = c + 1
                break
    return code


@_jit
def sort_burst(buf, start, plen, msgid, sysid, ok, known, hot_ids, hot_sizes, tick_at, tick_ms):
    """The packets of a burst that passed the checks (``ok``) from known systems, sorted for
    bulk filing: ``kind`` per packet (-1 failed a check, -2 unknown system, ``k`` for message
    ``hot_ids[k]``, ``len(hot_ids)`` for any other message), the hot packets' indices grouped by
    kind in arrival order (``order[bounds[k]:bounds[k + 1]]``), their payloads as rows of
    ``hot_sizes[k]`` bytes (zero-padded) in that order (kind ``k`` from ``row_at[k]``), and each
    packet's tick: the uint32 at byte ``tick_at[k]`` of its payload, divided by ``tick_ms[k]``
    and rounded half to even when ``tick_ms[k] > 0`` (a ``time_boot_ms``)."""
    n = start.shape[0]
    n_hot = hot_ids.shape[0]
    kind = np.empty(n, dtype=np.int64)
    count = np.zeros(n_hot + 1, dtype=np.int64)
    for j in range(n):
        if not ok[j]:
            kind[j] = -1
        elif not known[j]:
            kind[j] = -2
        else:
            k = n_hot
            for h in range(n_hot):
                if msgid[j] == hot_ids[h]:
                    k = h
                    break
            kind[j] = k
            count[k] += 1
    bounds = np.zeros(n_hot + 1, dtype=np.int64)
    row_at = np.zeros(n_hot + 1, dtype=np.int64)
    for h in range(n_hot):
        bounds[h + 1] = bounds[h] + count[h]
        row_at[h + 1] = row_at[h] + count[h] * hot_sizes[h]
    order = np.empty(bounds[n_hot], dtype=np.int64)
    rows = np.zeros(row_at[n_hot], dtype=np.uint8)
    tick = np.zeros(n, dtype=np.int64)
    fill = bounds[:n_hot].copy()
    for j in range(n):
        k = kind[j]
        if k < 0 or k >= n_hot:
            continue
        q = fill[k]
        fill[k] += 1
        order[q] = j
        size = hot_sizes[k]
        at = row_at[k] + (q - bounds[k]) * size
        src = start[j] + 10
        for b in range(min(plen[j], size)):
            rows[at + b] = buf[src + b]
        t0 = at + tick_at[k]
        u = np.int64(rows[t0]) | np.int64(rows[t0 + 1]) << 8 | np.int64(rows[t0 + 2]) << 16 | np.int64(rows[t0 + 3]) << 24
        if tick_ms[k] > 0:
            tick[j] = np.int64(np.rint(u / tick_ms[k]))
        else:
            tick[j] = u
    return kind, order, bounds, rows, row_at, tick


@_jit
def scan_detections(lo, hi, endpoint, offsets, info, endpoint_pos, scale):
    """The detections of each scan (rows ``lo[s]:hi[s]`` of a tick's, in scan order) in the local
    frame: ``endpoint_pos[endpoint] + offsets * scale`` (``codec.offsets_to_local``, the same
    operations) and the payload read from ``info`` (``codec.info_payload``)."""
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


@_jit
def senders(sysid, use, off_clock):
    """The systems of a burst's packets ``use`` (sysids < 256), in the order they first appear:
    ``(sysid, its last packet, its last packet in ``off_clock``  or -1)``."""
    last = np.full(256, -1, dtype=np.int64)
    last_off = np.full(256, -1, dtype=np.int64)
    order = np.empty(256, dtype=np.int64)
    n = 0
    for j in range(sysid.shape[0]):
        if not use[j]:
            continue
        sy = sysid[j]
        if last[sy] < 0:
            order[n] = sy
            n += 1
        last[sy] = j
        if off_clock[j]:
            last_off[sy] = j
    sys_out = order[:n].copy()
    return sys_out, last[sys_out], last_off[sys_out]


@_jit
def detection_heads(part, parts, count, bounds, per_msg):
    """The per-message fields of one tick's CUAS_DETECTIONS records, endpoint by endpoint: each
    endpoint's ``ceil(n / per_msg)`` parts numbered from 0, their number, and how many of the
    endpoint's ``n = bounds[e + 1] - bounds[e]`` detections each carries."""
    r = 0
    for e in range(bounds.shape[0] - 1):
        n = bounds[e + 1] - bounds[e]
        m = (n + per_msg - 1) // per_msg
        for j in range(m):
            part[r] = j
            parts[r] = m
            count[r] = min(per_msg, n - per_msg * j)
            r += 1


@_jit
def pack_detections(dx, dy, info, endpoint, bounds, first, offsets, det_info, per_msg):
    """Write one tick's detections into their CUAS_DETECTIONS records (the fields ``dx``, ``dy``,
    ``info`` of ``codec.DET_DTYPE``): detection ``k`` of endpoint ``e`` is number
    ``j = k - bounds[e]`` of it, in part ``first[e] + j // per_msg`` at ``j % per_msg``."""
    for k in range(endpoint.shape[0]):
        e = endpoint[k]
        j = k - bounds[e]
        row = first[e] + j // per_msg
        col = j % per_msg
        dx[row, col] = offsets[k, 0]
        dy[row, col] = offsets[k, 1]
        info[row, col] = det_info[k]


@_jit
def unpack_detections(count, dx, dy, info, parts, per_msg):
    """One tick's CUAS_DETECTIONS records (fields ``count``, ``dx``, ``dy``, ``info`` of
    ``codec.DET_DTYPE``), endpoint by endpoint (``parts[e]`` messages each): the detections in
    order as ``offsets (K, 2) int16, info (K,) uint8`` and the number of each endpoint's."""
    m = count.shape[0]
    total = 0
    for r in range(m):
        total += min(count[r], per_msg)
    offsets = np.empty((total, 2), dtype=np.int16)
    out_info = np.empty(total, dtype=np.uint8)
    rows = np.zeros(parts.shape[0], dtype=np.int64)
    k = 0
    r = 0
    for e in range(parts.shape[0]):
        for _ in range(parts[e]):
            c = min(count[r], per_msg)
            for j in range(c):
                offsets[k, 0] = dx[r, j]
                offsets[k, 1] = dy[r, j]
                out_info[k] = info[r, j]
                k += 1
            rows[e] += c
            r += 1
    return offsets, out_info, rows


@_jit
def _wrap(x):
    """``codec.wrap``: an angle into [-pi, pi), the same operations."""
    return (x + math.pi) % (2.0 * math.pi) - math.pi


@_jit
def _clip(x, lo, hi):
    """np.clip: NaN stays NaN, a value equal to a bound is kept (with its zero's sign)."""
    if x < lo:
        return lo
    if x > hi:
        return hi
    return x


@_jit
def command_fields(sr, sin_a, cos_a, heading_rate, eo_rate, radar_on, emp, jam, spoof, hack, gr_rate, v_max, v_as):
    """``codec.command_wire``'s values from sanitized actions (the moving angle's sine and
    cosine numpy's): the NED velocity setpoint, yaw rate, EO rate and radar rates as float32
    keeps them, the effector bits. Returns ``vn, ve, yaw_rate, eo_rate, flags, gr_rate``."""
    n = sr.shape[0]
    vn, ve, yaw, eo = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    flags = np.empty(n, dtype=np.uint8)
    for i in range(n):
        speed = sr[i] * v_max
        vn[i] = np.float64(np.float32(speed * sin_a[i]))
        ve[i] = np.float64(np.float32(speed * cos_a[i]))
        yaw[i] = np.float64(np.float32(-heading_rate[i] * v_as))
        eo[i] = np.float64(np.float32(eo_rate[i]))
        f = 0
        if radar_on[i] > 0.5:
            f += 1
        if emp[i] > 0.5:
            f += 2
        if jam[i] > 0.5:
            f += 4
        if spoof[i] > 0.5:
            f += 8
        if hack[i] > 0.5:
            f += 16
        flags[i] = f
    gr = np.empty(gr_rate.shape[0])
    for g in range(gr_rate.shape[0]):
        gr[g] = np.float64(np.float32(gr_rate[g]))
    return vn, ve, yaw, eo, flags, gr


@_jit
def action_fields(vn, ve, yaw_rate, eo_rate, flags, gr_rate, v_max, v_as):
    """``codec.actions_from_wire``'s values but the moving angle (``np.arctan2``, numpy's): the
    speed ratio ``clip(hypot(vn, ve) / v_max, 0, 1)``, the heading rate ``clip(-yaw_rate / v_as,
    -1, 1)``, the EO and radar rates clipped (NaN stays NaN), the effector bits as flags.
    Returns ``sr, heading_rate, eo_rate, flags (5, N), gr_rate``."""
    n = vn.shape[0]
    sr, hr, eo = np.empty(n), np.empty(n), np.empty(n)
    out = np.empty((5, n), dtype=np.bool_)
    for i in range(n):
        sr[i] = _clip(math.hypot(vn[i], ve[i]) / v_max, 0.0, 1.0) if v_max > 0 else 0.0
        hr[i] = _clip(-yaw_rate[i] / v_as, -1.0, 1.0) if v_as > 0 else 0.0
        eo[i] = _clip(eo_rate[i], -1.0, 1.0)
        f = flags[i]
        out[0, i] = (f & 1) > 0
        out[1, i] = (f & 2) > 0
        out[2, i] = (f & 4) > 0
        out[3, i] = (f & 8) > 0
        out[4, i] = (f & 16) > 0
    gr = np.empty(gr_rate.shape[0])
    for g in range(gr_rate.shape[0]):
        gr[g] = _clip(gr_rate[g], -1.0, 1.0)
    return sr, hr, eo, out, gr


@_jit
def roundtrip_fields(sr, sin_a, cos_a, heading_rate, eo_rate, radar_on, emp, jam, spoof, hack, gr_rate, v_max, v_as):
    """``command_fields`` then ``action_fields`` on its values: what the vehicles make of the
    wire values of sanitized actions (the in-process link). Returns ``vn, ve`` (for numpy's
    ``arctan2``) and ``action_fields``' ``sr, heading_rate, eo_rate, flags (5, N), gr_rate``."""
    vn, ve, yaw, eo, flags, gr = command_fields(sr, sin_a, cos_a, heading_rate, eo_rate, radar_on, emp, jam, spoof,
                                                hack, gr_rate, v_max, v_as)
    sr2, hr2, eo2, fl2, gr2 = action_fields(vn, ve, yaw, eo, flags, gr, v_max, v_as)
    return vn, ve, sr2, hr2, eo2, fl2, gr2


@_jit
def vehicle_fields(cmd_tick, tick, fire, radar_on, radar_bit, mode, guided, t_s, sp_time_s, timeout, sp_vn, sp_ve,
                   sp_yaw_rate, eo_rate, gr_rate, v_max, v_as):
    """``AllyAutopilots.actions``' wire values, then ``action_fields`` on them: this tick's
    effector bits and the radar switch, the setpoint where fresh (guided, not older than
    ``timeout``: ``t_s - sp_time_s <= timeout``) else zero. Returns ``vn, ve`` (for numpy's
    ``arctan2``) and ``action_fields``' ``sr, heading_rate, eo_rate, flags (5, N), gr_rate``."""
    n = cmd_tick.shape[0]
    vn, ve, yaw = np.empty(n), np.empty(n), np.empty(n)
    flags = np.empty(n, dtype=np.uint8)
    for i in range(n):
        f = np.uint8(fire[i]) if cmd_tick[i] == tick else np.uint8(0)
        flags[i] = f | (np.uint8(radar_on[i]) * np.uint8(radar_bit))
        fresh = mode[i] == guided and t_s - sp_time_s[i] <= timeout[i]
        vn[i] = sp_vn[i] if fresh else 0.0
        ve[i] = sp_ve[i] if fresh else 0.0
        yaw[i] = sp_yaw_rate[i] if fresh else 0.0
    sr, hr, eo, fl, gr = action_fields(vn, ve, yaw, eo_rate, flags, gr_rate, v_max, v_as)
    return vn, ve, sr, hr, eo, fl, gr


@_jit
def ally_telemetry(pos, vel, heading, eo, functional, radar_on, emp_used, gcs_controlled, bits):
    """``vehicles.world_wire``'s telemetry columns as float32 keeps them (north, east, vn, ve, the NED yaw
    ``wrap(pi/2 - heading)``, the EO angle) and the status bits (``bits``: the values of
    A_FUNCTIONAL, A_RADAR_ON, A_EMP_USED, A_GCS_CONTROLLED, A_RADAR_ACTIVE, A_EO_ACTIVE |
    A_RF_ACTIVE)."""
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
        if functional[i]:
            f += bits[0] + bits[5]
            if radar_on[i]:
                f += bits[4]
        if radar_on[i]:
            f += bits[1]
        if emp_used[i]:
            f += bits[2]
        if gcs_controlled[i]:
            f += bits[3]
        flags[i] = f
    return cols, flags


@_jit
def quantise_detections(det_sensor, det_pos, det_payload, sensor_kind, sensor_owner, n_gr, endpoint_pos, scale):
    """``vehicles.world_wire``'s per-detection values: the endpoint (ground sensor ``g`` -> ``g``, an
    ally's sensor -> ``n_gr`` + its owner), the offset from the endpoint's wire position in
    int16 units (``quantise_offsets``: ``rint((p - s) * scale)`` clipped to +-32767) and the info
    byte (``det_info``: payload + 1 in the high nibble, the sensor's slot in the low one)."""
    k = det_sensor.shape[0]
    endpoint = np.empty(k, dtype=np.int64)
    offsets = np.empty((k, 2), dtype=np.int16)
    info = np.empty(k, dtype=np.uint8)
    for q in range(k):
        s = det_sensor[q]
        if s < n_gr:
            e, slot = s, 0
        else:
            e, slot = n_gr + sensor_owner[s], sensor_kind[s] - 1
        endpoint[q] = e
        for c in range(2):
            v = np.rint((det_pos[q, c] - endpoint_pos[e, c]) * scale)
            offsets[q, c] = np.int16(min(max(v, -32767.0), 32767.0))
        info[q] = np.uint8(((det_payload[q] + 1) << 4 | slot) & 0xFF)
    return endpoint, offsets, info


@_jit
def allies_view(north, east, vn, ve, yaw, flags, bits):
    """The GCS's view of the allies' wire telemetry (``tick_data_from_wire``): local position
    and velocity (x east, y north), the local heading ``wrap(pi/2 - yaw)``, and the status bits
    ``bits`` (A_FUNCTIONAL, A_RADAR_ON, A_EMP_USED) as flags. Returns ``pos, vel, heading,
    status (3, N)``."""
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
    """The scans of a tick (``tick_data_from_wire``): every active ground radar, then each
    ally's active slots (the ``slot_bits`` of its flags) in slot order; ``bounds[4 e + s]`` is
    the first detection row of endpoint ``e``'s slot ``s`` (a ground radar has one scan over its
    four). Returns per scan ``owner`` (its endpoint), ``lo, hi`` (its rows), ``code`` (its
    kind), and ``ally, slot`` of the allies' scans."""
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
def wire_values(pos, vel, heading, eo, functional, radar_on, emp_used, gcs_controlled, ally_bits, gr_pos, det_sensor,
                det_pos, det_payload, sensor_kind, sensor_owner, res_mm):
    """``vehicles.world_wire``'s values in one call: ``ally_telemetry``, every endpoint's wire
    position (the ground radars' float32, then the allies' east and north), and
    ``quantise_detections`` against them. Returns ``cols (6, N), flags, endpoint_pos, endpoint,
    offsets, info``."""
    n, n_gr = pos.shape[0], gr_pos.shape[0]
    cols, flags = ally_telemetry(pos, vel, heading, eo, functional, radar_on, emp_used, gcs_controlled, ally_bits)
    spos = np.empty((n_gr + n, 2))
    for g in range(n_gr):
        spos[g, 0], spos[g, 1] = np.float64(np.float32(gr_pos[g, 0])), np.float64(np.float32(gr_pos[g, 1]))
    for i in range(n):
        spos[n_gr + i, 0], spos[n_gr + i, 1] = cols[1, i], cols[0, i]
    endpoint, offsets, info = quantise_detections(det_sensor, det_pos, det_payload, sensor_kind, sensor_owner, n_gr,
                                                  spos, 1000.0 / res_mm)
    return cols, flags, spos, endpoint, offsets, info


@_jit
def _scans(key, flags, slot_bits, slot_codes, gr_active, gr_code, endpoint, offsets, info, spos, res_mm):
    """The scans of ``tick_data_from_wire`` from the detections' sorted ``key`` (endpoint * 4 +
    slot): each endpoint's slots' rows (``searchsorted``), ``scan_layout``, ``scan_detections``
    and each scan's sensor position (``spos``: every endpoint's). Returns ``sensor_pos, lens,
    codes, det_pos, payload, owner, ally, slot``."""
    b = np.searchsorted(key, np.arange(spos.shape[0] * 4 + 1))
    owner, lo, hi, codes, ally, slot = scan_layout(b, flags, slot_bits, slot_codes, gr_active, gr_code,
                                                   spos.shape[0] - flags.shape[0])
    fpos, payload = scan_detections(lo, hi, endpoint, offsets, info, spos, res_mm / 1000.0)
    owner_pos = np.empty((owner.shape[0], 2))
    for s in range(owner.shape[0]):
        owner_pos[s, 0], owner_pos[s, 1] = spos[owner[s], 0], spos[owner[s], 1]
    return owner_pos, hi - lo, codes, fpos, payload, owner, ally, slot


@_jit
def inproc_view(pos, vel, heading, eo, functional, radar_on, emp_used, gcs_controlled, ally_bits, gr_pos, det_sensor,
                det_pos, det_payload, sensor_kind, sensor_owner, res_mm, gr_active, status_bits, slot_bits, slot_codes,
                gr_code):
    """The in-process link's tick (``InprocLink._data``): ``vehicles.world_wire``'s values then
    ``sim_vehicles.ticks.tick_data_from_wire``'s, in one call: ``ally_telemetry``, the ground radars'
    float32 positions, ``quantise_detections``, ``allies_view``, the rows of each endpoint's
    slots (``searchsorted``: the world's detections come sorted by sensor, so by endpoint and
    slot), ``scan_layout`` and ``scan_detections``. Returns the view's ``pos, vel, heading, eo,
    status (3, N)`` and the scans' ``sensor_pos, lens, codes, det_pos, payload, owner, ally, slot``."""
    cols, flags, spos, endpoint, offsets, info = wire_values(pos, vel, heading, eo, functional, radar_on, emp_used,
                                                             gcs_controlled, ally_bits, gr_pos, det_sensor, det_pos,
                                                             det_payload, sensor_kind, sensor_owner, res_mm)
    vpos, vvel, vheading, status = allies_view(cols[0], cols[1], cols[2], cols[3], cols[4], flags, status_bits)
    key = np.empty(endpoint.shape[0], dtype=np.int64)
    for q in range(endpoint.shape[0]):
        key[q] = endpoint[q] * 4 + (np.int64(info[q]) & 0x0F)
    owner_pos, lens, codes, fpos, payload, owner, ally, slot = _scans(key, flags, slot_bits, slot_codes, gr_active,
                                                                     gr_code, endpoint, offsets, info, spos, res_mm)
    return vpos, vvel, vheading, cols[5].copy(), status, owner_pos, lens, codes, fpos, payload, owner, ally, slot


@_jit
def wire_view(north, east, vn, ve, yaw, eo, flags, gr_pos, gr_active, det_count, det_dx, det_dy, det_info, parts,
              per_msg, res_mm, status_bits, slot_bits, slot_codes, gr_code):
    """The MAVLink link's tick (``MavlinkLink._tick_data``) from its payloads' fields: the
    telemetry's float32 as float64, ``unpack_detections`` (``parts[e]`` messages of endpoint
    ``e``), ``allies_view``, the rows of each endpoint's slots (``searchsorted``), ``scan_layout``
    and ``scan_detections``, what ``tick_data_from_wire`` computes. The first value is False
    (and nothing else is computed) when the detections' slots are not in order within their
    endpoints (only a third party sends that): numpy's search, not this one, defines the
    answer then. Otherwise the rest is ``inproc_view``'s."""
    n, n_gr = north.shape[0], gr_pos.shape[0]
    cols = np.empty((6, n))
    for i in range(n):
        cols[0, i], cols[1, i], cols[2, i] = np.float64(north[i]), np.float64(east[i]), np.float64(vn[i])
        cols[3, i], cols[4, i], cols[5, i] = np.float64(ve[i]), np.float64(yaw[i]), np.float64(eo[i])
    offsets, info, counts = unpack_detections(det_count, det_dx, det_dy, det_info, parts, per_msg)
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
    vpos, vvel, vheading, status = allies_view(cols[0], cols[1], cols[2], cols[3], cols[4], flags, status_bits)
    if not ordered:
        z, zi = np.zeros((0, 2)), np.zeros(0, dtype=np.int64)
        return False, vpos, vvel, vheading, cols[5].copy(), status, z, zi, zi, z, zi, zi, zi, zi
    spos = np.empty((n_gr + n, 2))
    for g in range(n_gr):
        spos[g, 0], spos[g, 1] = gr_pos[g, 0], gr_pos[g, 1]
    for i in range(n):
        spos[n_gr + i, 0], spos[n_gr + i, 1] = vpos[i, 0], vpos[i, 1]
    owner_pos, lens, codes, fpos, payload, owner, ally, slot = _scans(key, flags, slot_bits, slot_codes, gr_active,
                                                                     gr_code, endpoint, offsets, info, spos, res_mm)
    return True, vpos, vvel, vheading, cols[5].copy(), status, owner_pos, lens, codes, fpos, payload, owner, ally, slot


@_jit
def _put(buf, o, src, n):
    for j in range(n):
        buf[o + j] = src[j]


@_jit
def batch_payload(pos, vel, heading, eo, functional, radar_on, emp_used, gcs_controlled, ally_bits, gr_pos, det_sensor,
                  det_pos, det_payload, sensor_kind, sensor_owner, res_mm, tick, t_ms, alt_z, gr_heading, gr_active,
                  rewards, size, at, ids, per_msg):
    """The swarm's batch of one tick (``Swarm._send_batch``) in one pass: ``wire_values``, then
    every payload in wire order, as ``codec.records`` and ``codec.detection_records`` write
    them (fields not set are zero), laid out endpoint by endpoint (``n_gr`` radars, then the
    allies): a radar's CUAS_SENSOR_STATE, an ally's LOCAL_POSITION_NED, ATTITUDE and
    CUAS_ALLY_STATE, then the endpoint's CUAS_DETECTIONS parts. ``size[b]`` is the payload size
    of block ``b`` (those five messages, ids ``ids``) and ``at[b, f]`` the byte offset of its
    ``f``-th field (``codec.batch_fields``). Returns ``payload, endpoint, msgid, pstart, psize``:
    packet ``k`` is ``payload[pstart[k]:pstart[k] + psize[k]]``, sent by ``endpoint[k]``."""
    n, n_gr = pos.shape[0], gr_pos.shape[0]
    n_ep = n_gr + n
    cols, flags, spos, endpoint_d, offsets, info = wire_values(pos, vel, heading, eo, functional, radar_on, emp_used,
                                                               gcs_controlled, ally_bits, gr_pos, det_sensor, det_pos,
                                                               det_payload, sensor_kind, sensor_owner, res_mm)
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
        parts[e] = (c + per_msg - 1) // per_msg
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
        s_f4[0] = gr_heading[g]
        _put(payload, o + at[0, 3], scratch, 4)
        payload[o + at[0, 4]] = 1 if gr_active[g] else 0
        payload[o + at[0, 5]] = parts[g]
    for i in range(n):
        o = base[1] + i * size[1]  # LOCAL_POSITION_NED
        s_u4[0] = t_ms
        _put(payload, o + at[1, 0], scratch, 4)
        for f, v in ((1, cols[0, i]), (2, cols[1, i]), (3, alt_z), (4, cols[2, i]), (5, cols[3, i])):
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
        s_f8[0] = rewards[i]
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
            payload[o + at[4, 6]] = min(per_msg, c - per_msg * j)
    for q in range(endpoint_d.shape[0]):  # and their rows
        e = endpoint_d[q]
        j = q - bounds[e]
        o = base[4] + (first[e] + j // per_msg) * size[4]
        col = j % per_msg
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


def compile_all() -> None:
    """Compile (or load from the cache) every kernel with the argument types the codec uses."""
    u8, i64 = np.zeros(64, dtype=np.uint8), np.zeros(4, dtype=np.int64)
    frame_packets(u8, i64[:1], i64[:1] + 1, i64[:1], i64[:1], i64[:1], i64[:1], i64[:1], i64[:1].copy(),
                  np.zeros(64, dtype=np.uint8), np.zeros(2, dtype=np.int64))
    datagrams(np.zeros(2, dtype=np.int64), i64[:1], 1400)
    frame_datagrams(u8, i64[:1], i64[:1] + 1, i64[:1], np.zeros(65536, dtype=np.int64), i64[:1], i64[:1],
                    np.zeros((1, 3), dtype=np.int64), 1400)
    for buf in (u8, np.frombuffer(bytes(64), dtype=np.uint8)):  # a received datagram's bytes are read-only
        scan_datagrams(buf, np.array([0, 64], dtype=np.int64), np.full(65536, -1, dtype=np.int64))
        gather_payloads(buf, i64[:1], i64[:1], 28)
        own_commands(buf, i64[:1], i64[:1], i64[:1], np.ones(1, dtype=np.bool_), i64[:1], i64[:1], i64[:1], i64[:3],
                     i64[:3], i64[:3])
        b1 = np.ones(1, dtype=np.bool_)
        sort_burst(buf, i64[:1], i64[:1], i64[:1], i64[:1], b1, b1, i64[:2], i64[:2] + 4, i64[:2], np.zeros(2))

    b1 = np.ones(1, dtype=np.bool_)
    senders(i64[:1], b1, b1)
    scan_detections(i64[:1], i64[:1], i64[:1], np.zeros((1, 2), dtype=np.int16), u8[:1], np.zeros((1, 2)), 0.1)
    rec = np.zeros(1, dtype=DET_DTYPE)
    pack_detections(rec["dx"], rec["dy"], rec["info"], i64[:1], i64[:2], i64[:1], np.zeros((1, 2), dtype=np.int16),
                    u8[:1], DET_PER_MSG)
    detection_heads(rec["part"], rec["parts"], rec["count"], i64[:2], DET_PER_MSG)
    rec = np.frombuffer(bytes(DET_DTYPE.itemsize), dtype=DET_DTYPE)  # joined payloads: read-only
    unpack_detections(rec["count"], rec["dx"], rec["dy"], rec["info"], np.ones(1, dtype=np.int64), DET_PER_MSG)
    f1 = np.zeros(1)
    command_fields(f1, f1, f1, f1, f1, b1, b1, b1, b1, b1, f1, 1.0, 1.0)
    action_fields(f1, f1, f1, f1, u8[:1], f1, 1.0, 1.0)
    roundtrip_fields(f1, f1, f1, f1, f1, b1, b1, b1, b1, b1, f1, 1.0, 1.0)
    vehicle_fields(i64[:1], 1, u8[:1], b1, 1, i64[:1], 4, 1.0, f1, f1, f1, f1, f1, f1, f1, 1.0, 1.0)
    f2 = np.zeros((1, 2))
    ally_telemetry(f2, f2, f1, f1, b1, b1, b1, b1, i64[:4].repeat(2)[:6])
    quantise_detections(i64[:1], f2, i64[:1], i64[:1], i64[:1], 1, f2, 10.0)
    allies_view(f1, f1, f1, f1, f1, u8[:1], i64[:3])
    scan_layout(i64[:4], u8[:1], i64[:3], i64[:3], b1, 0, 1)
    inproc_view(f2, f2, f1, f1, b1, b1, b1, b1, i64[:4].repeat(2)[:6], f2, i64[:1], f2, i64[:1], i64[:1], i64[:1], 100,
                b1, i64[:3], i64[:3], i64[:3], 0)
    wire_values(f2, f2, f1, f1, b1, b1, b1, b1, i64[:4].repeat(2)[:6], f2, i64[:1], f2, i64[:1], i64[:1], i64[:1], 100)
    batch_payload(f2, f2, f1, f1, b1, b1, b1, b1, i64[:4].repeat(2)[:6], f2, i64[:1], f2, i64[:1], i64[:1], i64[:1], 100,
                  1, 1, -50.0, f1, b1, f1, i64[:4].repeat(2)[:5], np.zeros((5, 8), dtype=np.int64), i64[:4].repeat(2)[:5],
                  DET_PER_MSG)
    # the MAVLink link's payloads: fields of read-only records (np.frombuffer of received bytes)
    lp = np.frombuffer(bytes(28), dtype=[("t", "<u4"), ("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("vx", "<f4"),
                                         ("vy", "<f4"), ("vz", "<f4")])
    al = np.frombuffer(bytes(18), dtype=[("reward", "<f8"), ("tick", "<u4"), ("eo", "<f4"), ("flags", "u1"), ("parts", "u1")])
    for rec in (np.frombuffer(bytes(DET_DTYPE.itemsize), dtype=DET_DTYPE), np.frombuffer(b"", dtype=DET_DTYPE)):
        wire_view(lp["x"], lp["y"], lp["vx"], lp["vy"], lp["z"], al["eo"], al["flags"], f2, b1, rec["count"], rec["dx"],
                  rec["dy"], rec["info"], i64[:2], DET_PER_MSG, 100, i64[:3], i64[:3], i64[:3], 0)


if __name__ == "__main__":
    compile_all()
