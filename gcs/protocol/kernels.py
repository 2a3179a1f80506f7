"""Compiled loops of MAVLink 2 framing (numba, compiled once, cached on disk).

A lockstep tick of ``overloaded`` is ~250 packets from the swarm and ~100 from the ground
station; framed one by one in Python (a ``struct`` call, two CRC calls, a few slices and
concatenations each) that was 3-4 ms a tick for the swarm. These loops frame all of a tick's
packets in one call, with the same bytes as ``codec.Framer.frame`` packet by packet (the tests
compare them byte for byte). Only integer operations.

Parsing stays in Python (``codec.Framer.parse``): a datagram of the hot path holds two to six
packets, and a compiled scan of it was no faster than ``struct`` and ``fastcrc`` (14.5 against
13.7 us for a two-packet datagram, the same for six) once the numpy and dispatch overheads of
the call were paid.

- ``frame_packets``: unsigned MAVLink 2 packets (header, payload cut of its trailing zeros, CRC
  with the message's CRC extra) from payloads laid out in one buffer, each endpoint's sequence
  numbers advanced in packet order;
- ``datagrams``: consecutive packets of one endpoint grouped into datagrams of at most
  ``max_size`` bytes (a packet larger than that goes alone), as ``codec.Framer``'s callers do.

``python -m gcs.protocol.kernels`` compiles them (``make kernels`` does).
"""

from __future__ import annotations

import numpy as np
from numba import njit

_jit = njit(cache=True, error_model="numpy")


@_jit
def crc_accumulate(buf, lo, hi, crc):
    """MAVLink's CRC-16/MCRF4XX of ``buf[lo:hi]`` continued from ``crc``."""
    for k in range(lo, hi):
        tmp = (buf[k] ^ crc) & 0xFF
        tmp = (tmp ^ (tmp << 4)) & 0xFF
        crc = ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF
    return crc


@_jit
def _crc_byte(b, crc):
    tmp = (b ^ crc) & 0xFF
    tmp = (tmp ^ (tmp << 4)) & 0xFF
    return ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF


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


def compile_all() -> None:
    """Compile (or load from the cache) every kernel with the argument types the codec uses."""
    u8, i64 = np.zeros(64, dtype=np.uint8), np.zeros(4, dtype=np.int64)
    frame_packets(u8, i64[:1], i64[:1] + 1, i64[:1], i64[:1], i64[:1], i64[:1], i64[:1], i64[:1].copy(),
                  np.zeros(64, dtype=np.uint8), np.zeros(2, dtype=np.int64))
    datagrams(np.zeros(2, dtype=np.int64), i64[:1], 1400)


if __name__ == "__main__":
    compile_all()
