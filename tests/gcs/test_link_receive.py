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

from gcs.link.batches import _Batch
from gcs.link.mavlink import MavlinkLink
from gcs.link.wire import ALLY_DTYPE, ATT_DTYPE, ID_ALLY, ID_ATTITUDE, ID_DET, ID_LPN, ID_SENSOR, ID_STATUS, LPN_DTYPE
from sim_vehicles.protocol import codec, kernels

FUZZ = settings(max_examples=60, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
KEY = bytes(range(32))


def _link(key=None, bulk_min=0) -> MavlinkLink:
    link = MavlinkLink("decoy", listen=("127.0.0.1", 0), quiet=True, signing_key=key)
    link._max_ally, link._max_sensor = 5, codec.SENSOR_SYSID_BASE + 2
    link.bulk_min = bulk_min
    return link


def _state(link: MavlinkLink):
    batches = {t: {k: dict(getattr(b, k)) for k in _Batch.__slots__ if k != "count"} for t, b in link._batches.items()}
    vehicles = {
        s: (
            v.compid,
            v.addr,
            v.mav_type,
            v.mode,
            v.armed,
            {k: (val if isinstance(val, (bytes, tuple)) else val.get_msgbuf()) for k, val in v.last.items()},
        )
        for s, v in link.vehicles.items()
    }
    return (
        batches,
        vehicles,
        dict(link.counters),
        dict(link._status),
        dict(link._rt_status),
        link.messages_received,
        link.bytes_received,
        link.datagrams_received,
        link.fr.rejected,
        link._status_on_ctrl,
        link._next,
        link.trial_key,
    )


def _message(fr: codec.Framer, kind: int, tick: int, part: int, rng) -> bytes:
    dt_ms = 100
    if kind == ID_LPN:
        return fr.frame(
            kind, codec.records(fr, kind, 1, time_boot_ms=tick * dt_ms, x=rng.normal(), y=rng.normal()).tobytes()
        )
    if kind == ID_ATTITUDE:
        return fr.frame(kind, codec.records(fr, kind, 1, time_boot_ms=tick * dt_ms, yaw=rng.normal()).tobytes())
    if kind == ID_ALLY:
        return fr.frame(kind, codec.records(fr, kind, 1, tick=tick, reward=rng.normal(), det_parts=part).tobytes())
    if kind == ID_SENSOR:
        return fr.frame(kind, codec.records(fr, kind, 1, tick=tick, x=rng.normal(), active=1, det_parts=part).tobytes())
    if kind == ID_DET:
        return fr.frame(
            kind,
            codec.records(
                fr, kind, 1, tick=tick, res_mm=100, part=part, parts=part + 1, count=3, dx=rng.integers(-9, 9, 48)
            ).tobytes(),
        )
    if kind == ID_STATUS:
        return fr.encode(kind, 1 + part, tick, 0.5, 0.1, 5, 2, 0, 0, 7, 0, 0, 77, 1 + part % 2)
    d = codec.dialect()
    return fr.pack(d.MAVLink_heartbeat_message(2, 3, 128, part, 4, 3))


packet = st.tuples(
    st.sampled_from((ID_LPN, ID_ATTITUDE, ID_ALLY, ID_SENSOR, ID_DET, ID_STATUS, 0)),
    st.sampled_from((1, 2, 3, 5, 6, 9, 201, 202, 203, 250)),
    st.integers(0, 3),
    st.integers(0, 2),
)
datagram = st.tuples(
    st.lists(packet, min_size=1, max_size=8),
    st.integers(0, 2),
    st.booleans(),
    st.lists(st.tuples(st.integers(0, 10_000), st.integers(1, 255)), max_size=2),
)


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
        np.frombuffer(blob, dtype=np.uint8), bounds, codec.crc_extra_table()
    )
    reader = codec.Framer(codec.make_mav(9, 1), raw_ids=tuple(codec.dialect().mavlink_map))
    for d, data in enumerate(datas):
        items, nbad = reader.parse(data)
        mine = dgram == d
        assert nbad == bad[d]
        assert [(m, s, c) for m, s, c, _ in items] == list(
            zip(msgid[mine].tolist(), sysid[mine].tolist(), compid[mine].tolist())
        )
        payloads = kernels.gather_payloads(np.frombuffer(blob, dtype=np.uint8), start[mine], plen[mine], 400)
        for (m, _, _, value), row, p in zip(items, payloads, plen[mine].tolist()):
            size = reader.spec(m).size
            assert reader.spec(m).struct.unpack(row[:size].tobytes()) == value
            assert not row[min(p, size) :].any() or p > size


def _world_batch(link: MavlinkLink, w, rewards, reverse_slots: bool):
    """A world's tick as the GCS files it: the swarm's payloads (``Swarm._send_batch``'s
    records) in a ``_Batch``, and its status. ``reverse_slots``: each detection message's rows
    in reverse order (slots out of order within an endpoint, as only a third party sends)."""
    from gcs.link.wire import Status
    from sim_vehicles.vehicles import world_wire

    fr = link.fr
    allies, gr_pos, gr_active, det = world_wire(w, rewards)
    tick, n, g = w.tick, w.n_allies, w.n_gr
    t_ms = codec.tick_ms(tick, w.params.dt_s)
    dets, parts = codec.detection_records(tick, det)
    if reverse_slots:
        for r in dets:
            c = int(r["count"])
            for name in ("dx", "dy", "info"):
                r[name][:c] = r[name][:c][::-1].copy()
    b = _Batch()
    lpn = codec.records(
        fr,
        ID_LPN,
        n,
        time_boot_ms=t_ms,
        x=allies.north_m,
        y=allies.east_m,
        z=-codec.FLIGHT_ALT_M,
        vx=allies.vn_m_s,
        vy=allies.ve_m_s,
    )
    att = codec.records(fr, ID_ATTITUDE, n, time_boot_ms=t_ms, yaw=allies.yaw_rad)
    ally = codec.records(
        fr, ID_ALLY, n, tick=tick, eo_rad=allies.eo_rad, reward=allies.reward, flags=allies.flags, det_parts=parts[g:]
    )
    sensor = codec.records(
        fr,
        ID_SENSOR,
        g,
        tick=tick,
        x=gr_pos[:, 0],
        y=gr_pos[:, 1],
        heading_rad=w.gr_heading_rad,
        active=gr_active,
        det_parts=parts[:g],
    )
    for i in range(n):
        b.lpn[i + 1], b.att[i + 1], b.ally[i + 1] = lpn[i].tobytes(), att[i].tobytes(), ally[i].tobytes()
    for k in range(g):
        b.sensor[codec.SENSOR_SYSID_BASE + 1 + k] = sensor[k : k + 1].tolist()[0]
    owners = [codec.SENSOR_SYSID_BASE + 1 + k for k in range(g)] + list(range(1, n + 1))
    q = 0
    for s, c in zip(owners, parts.tolist()):
        for p in range(c):
            b.det[(s, p)] = dets[q].tobytes()
            q += 1
    st = Status(
        request_id=1,
        tick=tick,
        team_reward=0.25,
        dt_s=w.params.dt_s,
        n_allies=n,
        n_sensors=g,
        neutralized=int((~w.enemies.functional).sum()),
        allies_lost=0,
        n_msgs=b.size(),
        outcome=0,
        state=0,
        session=1,
        trial=1,
    )
    return st, b


@settings(max_examples=25, deadline=None, derandomize=True)
@given(
    scenario=st.sampled_from(["decoy", "default", "overloaded"]),
    seed=st.integers(0, 10**6),
    ticks=st.integers(0, 5),
    reverse_slots=st.booleans(),
)
def test_the_compiled_tick_view_is_tick_data_from_wire(scenario, seed, ticks, reverse_slots):
    """``_tick_data``'s one compiled pass (``kernels.wire_view``) gives what
    ``tick_data_from_wire`` gives for the same filed batch, bit for bit; detections out of slot
    order within an endpoint fall back to it."""
    used = _compare_tick_views(scenario, seed, ticks, reverse_slots)
    if not reverse_slots:
        assert used == [True]


def test_detections_out_of_slot_order_take_tick_data_from_wire():
    assert _compare_tick_views("overloaded", 3, 2, True) == [False]


def _compare_tick_views(scenario, seed, ticks, reverse_slots) -> list:
    from sim_vehicles.scenario import load_scenario
    from sim_vehicles.world import AllyActions, World

    w = World(load_scenario(scenario), seed=seed)
    g = np.random.default_rng(seed)
    rewards = g.normal(size=w.n_allies)
    for _ in range(ticks):
        act = AllyActions.hold(w.n_allies, max(w.n_gr, 1))
        act.speed_ratio[:], act.move_angle_rad[:] = g.random(w.n_allies), g.uniform(-4, 4, w.n_allies)
        act.radar_on[:] = g.random(w.n_allies) < 0.7
        rewards = w.step(act).ally_rewards
    link = _link()
    try:
        st_, b = _world_batch(link, w, rewards, reverse_slots)
        calls = []
        passes = codec.framing_kernels()
        real = passes.wire_view

        def spy(*a):
            out = real(*a)
            calls.append(out[0])
            return out

        passes.wire_view = spy
        try:
            one = link._tick_data(st_, b)
        finally:
            passes.wire_view = real
        lp = np.frombuffer(b"".join(b.lpn[s] for s in range(1, w.n_allies + 1)), dtype=LPN_DTYPE)
        at = np.frombuffer(b"".join(b.att[s] for s in range(1, w.n_allies + 1)), dtype=ATT_DTYPE)
        al = np.frombuffer(b"".join(b.ally[s] for s in range(1, w.n_allies + 1)), dtype=ALLY_DTYPE)
        sens = [b.sensor[codec.SENSOR_SYSID_BASE + 1 + k] for k in range(w.n_gr)]
        parts = [m[5] for m in sens] + al["det_parts"].tolist()
        owners = [codec.SENSOR_SYSID_BASE + 1 + k for k in range(w.n_gr)] + list(range(1, w.n_allies + 1))
        payloads = [b.det[(s, p)] for s, c in zip(owners, parts) for p in range(c)]
        gr_pos = np.array([[m[1], m[2]] for m in sens], dtype=np.float64).reshape(-1, 2)
        gr_active = np.array([bool(m[4]) for m in sens], dtype=bool)
        link_up, since = one.allies.link_up, one.allies.since_heartbeat_s
        two = link._tick_data_from_wire(st_, lp, at, al, sens, gr_pos, gr_active, payloads, parts, link_up, since)
    finally:
        link.close()
    assert one.t_s == two.t_s
    for part in ("allies", "status"):
        for name, v in vars(getattr(two, part)).items():
            x = getattr(getattr(one, part), name)
            if isinstance(v, np.ndarray):
                assert x.dtype == v.dtype and x.shape == v.shape and x.tobytes() == v.tobytes(), name
            else:
                assert x == v, name
    for x, v in zip(one.scans.flat, two.scans.flat):
        assert x.dtype == v.dtype and x.shape == v.shape and x.tobytes() == v.tobytes()
    assert [s.sensor_id for s in one.scans] == [s.sensor_id for s in two.scans]
    return calls
