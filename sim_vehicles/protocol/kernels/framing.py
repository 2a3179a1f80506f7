"""Compiled MAVLink 2 framing and scanning (numba): ``sim_vehicles.protocol.framing``'s passes.

The frame layout and the readable forms are in ``sim_vehicles.protocol.framing``; these loops
give the same bytes (only integer operations), one call for a tick's packets or a burst's
datagrams. Per datagram a compiled scan is no faster than ``Framer.parse`` once the call's
overheads are paid (14.5 against 13.7 us for a two-packet datagram): it pays when a large
burst's datagrams go in one call, which is how the links use it.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from sim_vehicles.protocol.records import Packets

_jit = njit(cache=True, error_model="numpy")


def _x25(x: int) -> int:
    """What the X.25 step adds for ``(byte ^ crc) & 0xFF == x``: ``crc = (crc >> 8) ^ _x25(x)``."""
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
def frame_packets(packets, crc_extra, senders, out, bounds):
    """Frame packet ``k`` of ``packets`` into ``out[bounds[k]:bounds[k + 1]]``, the sender's
    sequence number (``senders[e, 0]``) advanced in place; returns the bytes used."""
    payload = packets.payload
    o = 0
    for k in range(packets.start.shape[0]):
        lo = packets.start[k]
        n = packets.size[k]
        while n > 1 and payload[lo + n - 1] == 0:
            n -= 1
        e = packets.sender[k]
        mid = packets.msgid[k]
        bounds[k] = o
        out[o] = 0xFD
        out[o + 1] = n
        out[o + 2] = 0
        out[o + 3] = 0
        out[o + 4] = senders[e, 0]
        senders[e, 0] = (senders[e, 0] + 1) & 0xFF
        out[o + 5] = senders[e, 1]
        out[o + 6] = senders[e, 2]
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
    bounds[packets.start.shape[0]] = o
    return o


@_jit
def datagrams(bounds, group, max_size):
    """Consecutive packets of one group in datagrams of at most ``max_size`` bytes: ``lo, hi, group``."""
    n = group.shape[0]
    lo = np.empty(n, dtype=np.int64)
    hi = np.empty(n, dtype=np.int64)
    of = np.empty(n, dtype=np.int64)
    m = 0
    k = 0
    while k < n:
        start = bounds[k]
        g = group[k]
        k += 1
        while k < n and group[k] == g and bounds[k + 1] - start <= max_size:
            k += 1
        lo[m] = start
        hi[m] = bounds[k]
        of[m] = g
        m += 1
    return lo[:m], hi[:m], of[:m]


@_jit
def frame_datagrams(packets, crc_table, group, senders, max_size):
    """``frame_packets`` then ``datagrams``, the CRC extras looked up in ``crc_table``."""
    msgid = packets.msgid
    n = msgid.shape[0]
    total = 12 * n
    crc_extra = np.empty(n, dtype=np.int64)
    for k in range(n):
        total += packets.size[k]
        mid = msgid[k]
        if mid < 0 or mid >= crc_table.shape[0] or crc_table[mid] < 0:
            raise ValueError("frame_datagrams: a message id outside the dialect")
        crc_extra[k] = crc_table[mid]
    out = np.empty(total, dtype=np.uint8)
    bounds = np.empty(n + 1, dtype=np.int64)
    used = frame_packets(packets, crc_extra, senders, out, bounds)
    lo, hi, of = datagrams(bounds, group, max_size)
    dg = np.empty((lo.shape[0], 3), dtype=np.int64)
    dg[:, 0] = lo
    dg[:, 1] = hi
    dg[:, 2] = of
    return out[:used], bounds, dg


@_jit
def scan_datagrams(buf, bounds, crc_extra):
    """The frames that pass framing and CRC in each datagram, with the rules of ``Framer.parse``."""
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
    """The payloads of the frames at ``start`` as zero-padded rows of ``size`` bytes."""
    out = np.zeros((start.shape[0], size), dtype=np.uint8)
    for k in range(start.shape[0]):
        m = min(plen[k], size)
        at = start[k] + 10
        for j in range(m):
            out[k, j] = buf[at + j]
    return out


# -- entries: the NamedTuple arguments as plain tuples (``kernels.__init__``'s wrappers), rebuilt here -------


@_jit
def enter_frame_packets(packets, crc_extra, senders, out, bounds):
    return frame_packets(Packets(*packets), crc_extra, senders, out, bounds)


@_jit
def enter_frame_datagrams(packets, crc_table, group, senders, max_size):
    return frame_datagrams(Packets(*packets), crc_table, group, senders, max_size)
