"""MAVLink 2 framing of many packets at once: the readable references of the compiled passes.

A MAVLink 2 frame, byte by byte::

    0        magic 0xFD
    1        payload length n (trailing zero bytes of the payload are cut; at least one is kept)
    2        incompatibility flags: bit 0 = signed; any other bit set is a frame we cannot read
    3        compatibility flags (0)
    4        sequence number of the sending endpoint (wraps at 256)
    5        sysid of the sender
    6        compid of the sender
    7..9     message id, 24 bits little-endian
    10..     the payload, n bytes, fields in wire order (largest type first)
    10 + n   CRC-16/MCRF4XX (X.25) of bytes 1 .. 9 + n, then of the message's CRC extra byte,
             little-endian: a frame whose CRC extra is unknown cannot be checked
    12 + n   when signed, 13 bytes: link id, 48-bit timestamp, first 6 bytes of SHA-256(key, frame)

A lockstep tick is ~250 packets from the swarm and ~100 from the ground station: framed one by
one in Python (``Framer.frame``) that cost milliseconds, so a tick's packets are framed in one
compiled call (``frame_batch``), and a burst of received datagrams scanned in one
(``scan_burst``). The functions decorated with ``@kernel`` are the readable forms of those
passes (``sim_vehicles.protocol.kernels.framing`` compiles them; ``CUAS_KERNELS=0`` runs these):
only integer and byte operations, so the two agree bit for bit. pymavlink's encoder and decoder
are the reference of both (tests/gcs/test_protocol_kernels.py, tests/gcs/test_fuzz_codec.py).
"""

from __future__ import annotations

import numpy as np

from sim_vehicles.compiled import kernel
from sim_vehicles.protocol.dialect import crc_extra_table
from sim_vehicles.protocol.framer import Framer
from sim_vehicles.protocol.records import Burst, Packets

MAGIC = 0xFD
HEADER_BYTES = 10  # magic .. message id
CRC_BYTES = 2
SIGNATURE_BYTES = 13
UNSIGNED_OVERHEAD = HEADER_BYTES + CRC_BYTES  # 12: a frame is this plus its payload (plus a signature)


def _crc(data: bytes, crc: int = 0xFFFF) -> int:
    """X.25 (CRC-16/MCRF4XX) of ``data`` continued from ``crc``, as pymavlink's ``x25crc``."""
    for byte in data:
        tmp = (byte ^ crc) & 0xFF
        tmp = (tmp ^ (tmp << 4)) & 0xFF
        crc = (crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)
    return crc


@kernel("sim_vehicles.protocol.kernels:crc_accumulate")
def crc_accumulate(buf, lo, hi, crc):
    """MAVLink's CRC-16/MCRF4XX of ``buf[lo:hi]`` continued from ``crc``: per byte ``b``,
    ``t = (b ^ crc) & 0xFF; t ^= (t << 4) & 0xFF; crc = (crc >> 8) ^ (t << 8) ^ (t << 3) ^ (t >> 4)``."""
    return _crc(bytes(buf[lo:hi]), int(crc))


def _header(n: int, seq: int, sysid: int, compid: int, msgid: int) -> bytes:
    """Bytes 0..9 of an unsigned frame with an ``n``-byte payload."""
    return bytes([MAGIC, n, 0, 0, seq, sysid, compid, msgid & 0xFF, (msgid >> 8) & 0xFF, (msgid >> 16) & 0xFF])


@kernel("sim_vehicles.protocol.kernels:frame_packets")
def frame_packets(packets: Packets, crc_extra, senders, out, bounds):
    """Frame every packet of ``packets`` (unsigned) into ``out``, packet ``k`` at
    ``out[bounds[k]:bounds[k + 1]]``, its CRC extra ``crc_extra[k]``. ``senders`` are rows
    ``(next sequence number, sysid, compid)``, the sequence numbers advanced in place in packet
    order. ``out`` needs ``sum(size) + 12 * len(size)`` bytes; returns the bytes used."""
    used = 0
    n_packets = packets.start.shape[0]
    for k in range(n_packets):
        lo = int(packets.start[k])
        payload = packets.payload[lo : lo + int(packets.size[k])].tobytes()
        payload = payload.rstrip(b"\x00") or payload[:1]  # MAVLink 2 cuts the trailing zeros, keeps one byte
        sender = int(packets.sender[k])
        seq, sysid, compid = (int(v) for v in senders[sender])
        senders[sender, 0] = (seq + 1) & 0xFF
        frame = _header(len(payload), seq, sysid, compid, int(packets.msgid[k])) + payload
        crc = _crc(bytes([int(crc_extra[k])]), _crc(frame[1:]))
        frame += crc.to_bytes(CRC_BYTES, "little")
        out[used : used + len(frame)] = np.frombuffer(frame, dtype=np.uint8)
        bounds[k] = used
        used += len(frame)
    bounds[n_packets] = used
    return used


@kernel("sim_vehicles.protocol.kernels:datagrams")
def datagrams(bounds, group, max_size):
    """Consecutive packets of one ``group`` (packet ``k`` is ``bounds[k]:bounds[k + 1]``) put
    into datagrams of at most ``max_size`` bytes, greedily (a larger packet goes alone): the
    byte ranges ``lo, hi`` and the group of each datagram."""
    lo, hi, of = [], [], []
    n = group.shape[0]
    k = 0
    while k < n:
        first = k
        k += 1
        while k < n and group[k] == group[first] and bounds[k + 1] - bounds[first] <= max_size:
            k += 1
        lo.append(bounds[first])
        hi.append(bounds[k])
        of.append(group[first])
    return np.array(lo, dtype=np.int64), np.array(hi, dtype=np.int64), np.array(of, dtype=np.int64)


@kernel("sim_vehicles.protocol.kernels:frame_datagrams")
def frame_datagrams(packets: Packets, crc_table, group, senders, max_size):
    """``frame_packets`` then ``datagrams`` (grouped by ``group``), the CRC extra of each packet
    looked up by its message id in ``crc_table`` (an id outside the table or the dialect is a
    ValueError, before anything is framed). Returns the framed bytes, the packet bounds and the
    datagrams as rows ``(lo, hi, group)``."""
    msgid = packets.msgid
    if msgid.shape[0] and (msgid.min() < 0 or msgid.max() >= crc_table.shape[0] or (crc_table[msgid] < 0).any()):
        raise ValueError("frame_datagrams: a message id outside the dialect")
    n = msgid.shape[0]
    out = np.empty(UNSIGNED_OVERHEAD * n + int(packets.size.sum()), dtype=np.uint8)
    bounds = np.empty(n + 1, dtype=np.int64)
    used = frame_packets(packets, crc_table[msgid], senders, out, bounds)
    lo, hi, of = datagrams(bounds, group, max_size)
    return out[:used], bounds, np.stack((lo, hi, of), axis=1)


@kernel("sim_vehicles.protocol.kernels:scan_datagrams")
def scan_datagrams(buf, bounds, crc_extra):
    """The frames that pass the checks in each datagram ``buf[bounds[d]:bounds[d + 1]]`` (a frame
    never spans two), with the rules of ``Framer.parse``: a byte that is not the magic skips to
    the next magic; a frame too short, with unknown incompatibility flags, longer than the rest
    of its datagram, of a message not in the dialect (``crc_extra[msgid] < 0``) or with a bad
    CRC skips one byte; each skip is a bad packet of that datagram. Signatures are the caller's.
    Returns ``start, plen, msgid, sysid, compid, signed, dgram`` per frame, and ``bad``."""
    data = bytes(buf)
    found = []
    bad = np.zeros(bounds.shape[0] - 1, dtype=np.int64)
    for d in range(bounds.shape[0] - 1):
        i, end = int(bounds[d]), int(bounds[d + 1])
        while i < end:
            if data[i] != MAGIC:
                bad[d] += 1
                i = data.find(bytes([MAGIC]), i + 1, end)
                if i < 0:
                    break
                continue
            if i + UNSIGNED_OVERHEAD > end:
                bad[d] += 1
                break
            length, incompat = data[i + 1], data[i + 2]
            signed = incompat & 1
            total = UNSIGNED_OVERHEAD + length + SIGNATURE_BYTES * signed
            msgid = int.from_bytes(data[i + 7 : i + 10], "little")
            extra = int(crc_extra[msgid]) if msgid < crc_extra.shape[0] else -1
            crc_at = i + HEADER_BYTES + length
            if (
                incompat & ~1
                or i + total > end
                or extra < 0
                or _crc(bytes([extra]), _crc(data[i + 1 : crc_at]))
                != int.from_bytes(data[crc_at : crc_at + 2], "little")
            ):
                bad[d] += 1
                i += 1
                continue
            found.append((i, length, msgid, data[i + 5], data[i + 6], signed, d))
            i += total
    start, plen, msgid, sysid, compid, signed, dgram = np.array(found, dtype=np.int64).reshape(-1, 7).T.copy()
    return start, plen, msgid, sysid, compid, signed.astype(np.bool_), dgram, bad


@kernel("sim_vehicles.protocol.kernels:gather_payloads")
def gather_payloads(buf, start, plen, size):
    """The payloads of the frames at ``start`` as rows of ``size`` bytes: MAVLink 2's cut undone
    (zero-padded), a longer payload cut to ``size``."""
    rows = np.zeros((start.shape[0], size), dtype=np.uint8)
    for k in range(start.shape[0]):
        n = min(int(plen[k]), size)
        at = int(start[k]) + HEADER_BYTES
        rows[k, :n] = buf[at : at + n]
    return rows


def frame_batch(
    framers: list[Framer], endpoint, msgid, payload, pstart, psize, max_datagram: int = 1400, group=None
) -> tuple[bytes, list, list]:
    """Frame packet ``k`` (payload ``payload[pstart[k]:pstart[k] + psize[k]]`` in wire order,
    sent by ``framers[endpoint[k]]``) for all ``k`` at once, in order, each endpoint's sequence
    numbers advancing as if ``Framer.frame`` had been called packet by packet (the same bytes).
    Consecutive packets of one endpoint (or of one ``group``, a destination, when given) are
    grouped into datagrams of at most ``max_datagram`` bytes. Returns ``(buffer, packet bounds,
    [[lo, hi, endpoint or group] per datagram])``: packet ``k`` is ``buffer[bounds[k]:bounds[k +
    1]]``. One compiled call (``frame_datagrams``); signing endpoints are framed one packet at a
    time."""
    packets = Packets(
        payload=np.ascontiguousarray(payload, dtype=np.uint8).reshape(-1),
        start=np.ascontiguousarray(pstart, dtype=np.int64),
        size=np.ascontiguousarray(psize, dtype=np.int64),
        msgid=np.ascontiguousarray(msgid, dtype=np.int64),
        sender=np.ascontiguousarray(endpoint, dtype=np.int64),
    )
    group = packets.sender if group is None else np.ascontiguousarray(group, dtype=np.int64)
    if any(fr.mav.signing.sign_outgoing for fr in framers):
        raw = packets.payload.tobytes()
        pkts = [
            framers[e].frame(m, raw[a : a + z])
            for e, m, a, z in zip(
                packets.sender.tolist(), packets.msgid.tolist(), packets.start.tolist(), packets.size.tolist()
            )
        ]
        bounds = np.zeros(len(pkts) + 1, dtype=np.int64)
        np.cumsum([len(p) for p in pkts], out=bounds[1:])
        lo, hi, of = datagrams(bounds, group, max_datagram)
        return b"".join(pkts), bounds.tolist(), [[a, b, e] for a, b, e in zip(lo.tolist(), hi.tolist(), of.tolist())]
    mavs = [fr.mav for fr in framers]
    senders = np.array([(m.seq, m.srcSystem, m.srcComponent) for m in mavs], dtype=np.int64).reshape(-1, 3)
    out, bounds, dgrams = frame_datagrams(packets, crc_extra_table(), group, senders, max_datagram)
    for m, q in zip(mavs, senders[:, 0].tolist()):
        m.seq = q
    return out.tobytes(), bounds.tolist(), dgrams.tolist()


def scan_burst(datagrams: list[bytes], framers: list[Framer]) -> Burst:
    """Every packet of ``datagrams`` found and checked in one compiled call (``scan_datagrams``:
    framing and CRC, the rules of ``Framer.parse``); then, for datagram ``d`` received by
    ``framers[d]`` with a signing key, the signatures in arrival order (that endpoint's replay
    window): a rejected packet is counted bad and on its framer, as ``parse`` counts it."""
    blob = b"".join(datagrams)
    bounds = np.zeros(len(datagrams) + 1, dtype=np.int64)
    np.cumsum([len(d) for d in datagrams], out=bounds[1:])
    buf = np.frombuffer(blob, dtype=np.uint8)
    start, plen, msgid, sysid, compid, signed, dgram, bad = scan_datagrams(buf, bounds, crc_extra_table())
    ok = np.ones(start.shape[0], dtype=bool)
    if any(fr.mav.signing.secret_key is not None for fr in framers):
        for j, (i, p, sg, sy, co, d) in enumerate(
            zip(start.tolist(), plen.tolist(), signed.tolist(), sysid.tolist(), compid.tolist(), dgram.tolist())
        ):
            fr = framers[d]
            if fr.mav.signing.secret_key is not None and not fr.accepts_signature(blob, i, 25 + p, sg, sy, co):
                ok[j] = False
                bad[d] += 1
    return Burst(blob, buf, start, plen, msgid, sysid, compid, signed, dgram, bad, ok)
