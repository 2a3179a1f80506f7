"""The ground station link's bulk receive path against its datagram-by-datagram path.

``MavlinkLink._flush`` finds the packets of a large burst of datagrams in one compiled call
(``kernels.scan_datagrams``) and files the per-tick messages in bulk; a small burst goes
datagram by datagram (``_datagram_one``: ``Framer.parse`` and one message at a time). Forced
onto one path each (``bulk_min``) and fed the same datagrams (telemetry, detections, sensor states,
statuses, heartbeats, from known and unknown systems, several ticks, repeats, damage, signed
or not), both must leave the same state: batches, vehicles, counters, statuses.
"""

from __future__ import annotations

import time

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gcs.link.mavlink import ID_ALLY, ID_ATTITUDE, ID_DET, ID_LPN, ID_SENSOR, ID_STATUS, MavlinkLink, _Batch
from gcs.protocol import codec, kernels

FUZZ = settings(max_examples=60, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
KEY = bytes(range(32))


def _link(key=None, bulk_min=0) -> MavlinkLink:
    link = MavlinkLink("decoy", listen=("127.0.0.1", 0), quiet=True, signing_key=key)
    link._max_ally, link._max_sensor = 5, codec.SENSOR_SYSID_BASE + 2
    link.bulk_min = bulk_min
    return link


def _state(link: MavlinkLink):
    batches = {t: {k: dict(getattr(b, k)) for k in _Batch.__slots__ if k != "count"} for t, b in link._batches.items()}
    vehicles = {s: (v.compid, v.addr, v.mav_type, v.mode, v.armed,
                    {k: (val if isinstance(val, (bytes, tuple)) else val.get_msgbuf()) for k, val in v.last.items()})
                for s, v in link.vehicles.items()}
    return (batches, vehicles, dict(link.counters), dict(link._status), dict(link._rt_status), link.messages_received,
            link.bytes_received, link.datagrams_received, link.fr.rejected, link._status_on_ctrl)


def _message(fr: codec.Framer, kind: int, tick: int, part: int, rng) -> bytes:
    dt_ms = 100
    if kind == ID_LPN:
        return fr.frame(kind, codec.records(fr, kind, 1, time_boot_ms=tick * dt_ms, x=rng.normal(), y=rng.normal()).tobytes())
    if kind == ID_ATTITUDE:
        return fr.frame(kind, codec.records(fr, kind, 1, time_boot_ms=tick * dt_ms, yaw=rng.normal()).tobytes())
    if kind == ID_ALLY:
        return fr.frame(kind, codec.records(fr, kind, 1, tick=tick, reward=rng.normal(), det_parts=part).tobytes())
    if kind == ID_SENSOR:
        return fr.frame(kind, codec.records(fr, kind, 1, tick=tick, x=rng.normal(), active=1, det_parts=part).tobytes())
    if kind == ID_DET:
        return fr.frame(kind, codec.records(fr, kind, 1, tick=tick, res_mm=100, part=part, parts=part + 1, count=3,
                                            dx=rng.integers(-9, 9, 48)).tobytes())
    if kind == ID_STATUS:
        return fr.encode(kind, 1 + part, tick, 0.5, 0.1, 5, 2, 0, 0, 7, 0, 0)
    d = codec.dialect()
    return fr.pack(d.MAVLink_heartbeat_message(2, 3, 128, part, 4, 3))


packet = st.tuples(st.sampled_from((ID_LPN, ID_ATTITUDE, ID_ALLY, ID_SENSOR, ID_DET, ID_STATUS, 0)),
                   st.sampled_from((1, 2, 3, 5, 6, 9, 201, 202, 203, 250)), st.integers(0, 3), st.integers(0, 2))
datagram = st.tuples(st.lists(packet, min_size=1, max_size=8), st.integers(0, 2), st.booleans(),
                     st.lists(st.tuples(st.integers(0, 10_000), st.integers(1, 255)), max_size=2))


@FUZZ
@given(st.lists(datagram, min_size=1, max_size=12), st.booleans(), st.integers(0, 3))
def test_bulk_receive_leaves_the_state_of_packet_by_packet_handling(dgrams, signed, flush_every):
    rng = np.random.default_rng(0)
    key = KEY if signed else None
    framers = {}
    data = []
    for pk, port, on_clock, flips in dgrams:
        buf = b""
        for kind, sysid, tick, part in pk:
            fr = framers.get(sysid) or framers.setdefault(sysid, codec.Framer(codec.make_mav(sysid, 1, key)))
            buf += _message(fr, kind, tick, part, rng)
        b = bytearray(buf)
        for at, x in flips:
            b[at % len(b)] ^= x
        data.append((bytes(b), ("127.0.0.1", 40000 + port), on_clock))
    new, ref = _link(key), _link(key, bulk_min=10**9)
    try:
        now = time.monotonic()
        for i, (d, addr, clock) in enumerate(data):
            new._datagram(d, addr, clock)
            if flush_every and i % flush_every == 0:
                new._flush()
            ref._datagram(d, addr, clock)
            ref._flush()
        new._flush()
        for link in (new, ref):  # heartbeat times differ by when they were handled
            for v in link.vehicles.values():
                v.last_heartbeat = now if v.last_heartbeat > 0 else v.last_heartbeat
        assert _state(new) == _state(ref)
    finally:
        new.close()
        ref.close()


@FUZZ
@given(st.lists(st.binary(max_size=300), min_size=1, max_size=6), st.lists(datagram, max_size=4))
def test_scan_finds_what_the_parser_finds(noise, dgrams):
    fr = codec.Framer(codec.make_mav(3, 1))
    rng = np.random.default_rng(1)
    datas = [n.replace(b"\xfe", b"\xfd") for n in noise]
    for pk, _, _, flips in dgrams:
        b = bytearray(b"".join(_message(fr, kind, tick, part, rng) for kind, _, tick, part in pk))
        for at, x in flips:
            b[at % len(b)] ^= x
        datas.append(bytes(b))
    blob = b"".join(datas)
    bounds = np.concatenate(([0], np.cumsum([len(d) for d in datas]))).astype(np.int64)
    start, plen, msgid, sysid, compid, signed, dgram, bad = kernels.scan_datagrams(
        np.frombuffer(blob, dtype=np.uint8), bounds, codec.crc_extra_table())
    reader = codec.Framer(codec.make_mav(9, 1), raw_ids=tuple(codec.dialect().mavlink_map))
    for d, data in enumerate(datas):
        items, nbad = reader.parse(data)
        mine = dgram == d
        assert nbad == bad[d]
        assert [(m, s, c) for m, s, c, _ in items] == list(zip(msgid[mine].tolist(), sysid[mine].tolist(), compid[mine].tolist()))
        payloads = kernels.gather_payloads(np.frombuffer(blob, dtype=np.uint8), start[mine], plen[mine], 400)
        for (m, _, _, value), row, p in zip(items, payloads, plen[mine].tolist()):
            size = reader.spec(m).size
            assert reader.spec(m).struct.unpack(row[:size].tobytes()) == value
            assert not row[min(p, size):].any() or p > size
