"""Every pass of the protocol, compiled against its readable reference, bit for bit.

``sim_vehicles.protocol.kernels`` holds the numba forms; the production modules (``framing``,
``intake``, ``units``, ``detections``, ``views``, ``batch``) hold the readable ones, decorated
with ``@kernel``. Both are called here on the same arguments (on copies of those a pass writes
into) and must give the same bits and write the same; pymavlink's decoder is the reference of
the framing. Last, a tick's messages go round the wire with ``CUAS_KERNELS=0`` (every reference)
and give exactly what they give with the compiled passes.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim_vehicles.compiled import Kernel
from sim_vehicles.protocol import codec, kernels, passes
from tests.gcs._protocol_cases import FUZZ, KEY, framer, same, stepped_world, values

HOT = (32, 30, 54000, 54001, 54002, 54006, 84, 54003)
COMMANDS = (84, 54003, 54004)
ROOT = Path(__file__).resolve().parents[2]


def _both(kernel: Kernel, *args, writes: tuple = ()):
    """``kernel``'s reference and compiled form on ``args`` (each on its own copy of the arguments
    at ``writes``, which they write into): they must agree; returns the compiled one's result."""
    a = [x.copy() if k in writes else x for k, x in enumerate(args)]
    b = [x.copy() if k in writes else x for k, x in enumerate(args)]
    want = kernel.reference(*a)
    got = kernel.compiled()(*b)
    same(got, want, kernel.__name__)
    for k in writes:
        same(b[k], a[k], f"{kernel.__name__} writes argument {k}")
    return got


def test_every_pass_has_its_reference_and_its_compiled_form():
    names = set(passes.__all__)
    assert names == set(kernels.__all__) - {"compile_all"}
    for name in names:
        k = getattr(passes, name)
        assert isinstance(k, Kernel) and k.target == f"sim_vehicles.protocol.kernels:{name}", name
        assert k.compiled() is getattr(kernels, name), name
        assert k.reference.__module__.startswith("sim_vehicles.protocol.") and k.reference.__doc__, name


# -- framing ---------------------------------------------------------------------------------------

packet_lists = st.lists(
    st.tuples(
        st.sampled_from(HOT + (0, 1, 33, 76, 77, 22)), st.integers(0, 3), st.binary(max_size=40), st.integers(0, 60)
    ),
    max_size=30,
)


def _payloads(fr: codec.Framer, pk: list) -> tuple[list[bytes], codec.Packets]:
    """Each packet's payload (its bytes repeated to the message's size, then ``zeros`` trailing
    zeros) and all of them as ``Packets``."""
    payloads = []
    for mid, _, body, zeros in pk:
        size = fr.spec(mid).size
        p = bytearray((body * (size // max(len(body), 1) + 1))[:size] if body else bytes(size))
        if zeros:
            p[max(0, size - zeros) :] = bytes(min(zeros, size))
        payloads.append(bytes(p))
    sizes = np.array([len(p) for p in payloads], dtype=np.int64)
    i64 = np.int64
    return payloads, codec.Packets(
        np.frombuffer(b"".join(payloads), dtype=np.uint8).copy(),
        np.cumsum(sizes) - sizes,
        sizes,
        np.array([t[0] for t in pk], dtype=i64),
        np.array([t[1] for t in pk], dtype=i64),
    )


@FUZZ
@given(packet_lists, st.integers(0, 255), st.integers(12, 400))
def test_framing(pk, seq0, max_size):
    packets = _payloads(framer(), pk)[1]
    senders = np.array([((seq0 + 7 * s) % 256, s + 1, 1 + s % 2) for s in range(4)], dtype=np.int64)
    table = codec.crc_extra_table()
    out, bounds, dgrams = _both(passes.frame_datagrams, packets, table, packets.sender, senders, max_size, writes=(3,))
    _both(
        passes.frame_packets,
        packets,
        table[packets.msgid],
        senders,
        np.zeros(out.shape[0], dtype=np.uint8),
        np.zeros(len(pk) + 1, dtype=np.int64),
        writes=(2, 3, 4),
    )
    _both(passes.datagrams, bounds, packets.sender, max_size)
    for lo, hi in zip(bounds[:-1].tolist(), bounds[1:].tolist()):
        _both(passes.crc_accumulate, out, lo + 1, hi - 2, 0xFFFF)
    # pymavlink's decoder reads every datagram back: the messages, from their senders, none bad
    mav = codec.make_mav(255, 190)
    got = []
    for lo, hi, _ in dgrams.tolist():
        msgs, bad = codec.decode_datagram(mav, out[lo:hi].tobytes())
        assert bad == 0
        got += [(m.get_msgId(), m.get_srcSystem(), m.get_seq()) for m in msgs]
    seq = senders[:, 0].tolist()
    want = []
    for mid, s, _, _ in pk:
        want.append((mid, s + 1, seq[s]))
        seq[s] = (seq[s] + 1) % 256
    assert got == want


@FUZZ
@given(st.binary(max_size=300), st.integers(0, 0xFFFF))
def test_crc_is_pymavlinks(data, crc):
    from fastcrc import crc16
    from pymavlink.generator.mavcrc import x25crc

    buf = np.frombuffer(data, dtype=np.uint8).copy()
    got = _both(passes.crc_accumulate, buf, 0, len(data), crc)
    assert got == crc16.mcrf4xx(data, crc)
    if crc == 0xFFFF:
        assert got == x25crc(data).crc


@FUZZ
@given(
    st.lists(st.binary(max_size=200), max_size=4),
    packet_lists,
    st.lists(st.tuples(st.integers(0, 10**6), st.integers(1, 255)), max_size=4),
)
def test_scanning(noise, pk, flips):
    plain, signed = framer(3), framer(4, KEY)
    payloads, _ = _payloads(plain, pk)
    frames = [(signed if e == 3 else plain).frame(mid, p) for (mid, e, _, _), p in zip(pk, payloads)]
    clean = b"".join(f for (_, e, _, _), f in zip(pk, frames) if e != 3)
    damaged = bytearray(b"".join(frames))
    for at, x in flips:
        if damaged:
            damaged[at % len(damaged)] ^= x
    datas = [n.replace(b"\xfe", b"\xfd") for n in noise] + [clean, bytes(damaged)] + frames
    bounds = np.concatenate(([0], np.cumsum([len(d) for d in datas]))).astype(np.int64)
    buf = np.frombuffer(b"".join(datas), dtype=np.uint8)  # received bytes: read-only
    start, plen, msgid, sysid, compid, sig, dgram, bad = _both(
        passes.scan_datagrams, buf, bounds, codec.crc_extra_table()
    )
    _both(passes.gather_payloads, buf, start, plen, 40)
    msgs, nbad = codec.decode_datagram(codec.make_mav(255, 190), clean)  # pymavlink's decoder on the clean datagram
    d = len(noise)
    assert nbad == bad[d] == 0 and [m.get_msgId() for m in msgs] == msgid[dgram == d].tolist()


# -- intake ------------------------------------------------------------------------------------------


@FUZZ
@given(
    st.lists(
        st.tuples(
            st.integers(0, 3),
            st.sampled_from(COMMANDS + (32, 30, 54000, 54001, 54002, 0)),
            st.integers(0, 255),
            st.booleans(),
        ),
        min_size=1,
        max_size=40,
    ),
    st.integers(0, 2**32 - 1),
)
def test_intake(pk, seed):
    g = np.random.default_rng(seed)
    framers = [framer(s) for s in (1, 2, 201, 250)]
    fr = framers[0]
    frames = []
    for s, mid, target, cut in pk:
        rec = np.frombuffer(
            g.integers(0, 256, fr.spec(mid).size, dtype=np.uint8).tobytes(), dtype=fr.spec(mid).dtype
        ).copy()
        if "target_system" in rec.dtype.names:
            rec["target_system"] = target
            if cut:  # MAVLink 2 cuts the zeros from the target byte on
                raw = bytearray(rec.tobytes())
                at = rec.dtype.fields["target_system"][1]
                raw[at:] = bytes(len(raw) - at)
                rec = np.frombuffer(bytes(raw), dtype=rec.dtype)
        if mid in (32, 30):
            rec["time_boot_ms"] = g.integers(0, 10**6)
        frames.append(framers[s].frame(mid, rec.tobytes()))
    cuts = np.sort(g.choice(len(frames) + 1, size=min(3, len(frames)), replace=False)).tolist()
    datas = [b"".join(frames[a:b]) for a, b in zip([0] + cuts, cuts + [len(frames)]) if b > a] + [b"\x00\xfd\x01"]
    burst = codec.scan_burst(datas, [fr] * len(datas))
    n = burst.start.shape[0]
    known = g.random(n) < 0.8
    hot_ids = np.array([32, 30, 54001, 54000, 54002], dtype=np.int64)
    hot = codec.HotMessages(
        hot_ids,
        np.array([fr.spec(int(m)).size for m in hot_ids], dtype=np.int64),
        np.array([0, 0, fr.spec(54001).dtype.fields["tick"][1], 0, 0], dtype=np.int64),
        np.array([100.0, 100.0, 0.0, 0.0, 0.0]),
    )
    _both(passes.sort_burst, burst, known, hot)
    _both(passes.senders, burst.sysid, burst.ok & known, g.random(n) < 0.5)
    ids = np.array(COMMANDS, dtype=np.int64)
    commands = codec.OwnCommands(
        ids,
        np.array([0, 0, 1], dtype=np.int64),
        np.array([fr.spec(m).dtype.fields["target_system"][1] for m in COMMANDS], dtype=np.int64),
    )
    receiver_kind = g.integers(0, 3, len(datas)).astype(np.int64)
    receiver_sysid = g.choice([1, 2, 201], len(datas)).astype(np.int64)
    _both(passes.own_commands, burst, receiver_kind, receiver_sysid, commands)


# -- detections ----------------------------------------------------------------------------------------


@FUZZ
@given(st.lists(st.integers(0, 130), min_size=1, max_size=12), st.integers(0, 2**32 - 1), st.booleans())
def test_detection_records(counts, seed, damage):
    g = np.random.default_rng(seed)
    k = sum(counts)
    bounds = np.concatenate(([0], np.cumsum(counts))).astype(np.int64)
    det = codec.DetWire(
        res_mm=137,
        endpoint=np.repeat(np.arange(len(counts)), counts).astype(np.int64),
        offsets=g.integers(-32767, 32768, (k, 2)).astype(np.int16),
        info=g.integers(0, 256, k).astype(np.uint8),
        bounds=bounds,
    )
    rec, parts = codec.detection_records(7, det)
    empty = np.zeros_like(rec)
    _both(passes.detection_heads, empty, bounds, writes=(0,))
    first = np.cumsum(parts) - parts
    _both(passes.pack_detections, empty, det.endpoint, bounds, first, det.offsets, det.info, writes=(0,))
    if damage and len(rec):  # a count beyond the message's room is read as the room
        rec["count"][g.integers(len(rec))] = 255
    received = np.frombuffer(rec.tobytes(), dtype=codec.DET_DTYPE)
    offsets, info, rows = _both(passes.unpack_detections, received, parts)
    if not damage:
        same(offsets, det.offsets)
        same(info, det.info)
        assert rows.tolist() == counts


@FUZZ
@given(st.lists(st.integers(0, 9), min_size=1, max_size=30), st.integers(1, 5000), st.integers(0, 2**32 - 1))
def test_scan_detections(counts, res_mm, seed):
    g = np.random.default_rng(seed)
    n_ep, k = len(counts), sum(counts)
    endpoint = np.repeat(np.arange(n_ep), counts).astype(np.int64)
    bounds = np.concatenate(([0], np.cumsum(counts)))
    scans = np.sort(g.choice(n_ep, g.integers(0, n_ep + 1), replace=False))
    _both(
        passes.scan_detections,
        bounds[scans].astype(np.int64),
        bounds[scans + 1].astype(np.int64),
        endpoint,
        g.integers(-32767, 32768, (k, 2)).astype(np.int16),
        g.integers(0, 256, k).astype(np.uint8),
        g.uniform(-1e4, 1e4, (n_ep, 2)),
        res_mm / 1000.0,
    )


# -- the commands' values ------------------------------------------------------------------------------


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # numpy's, on the odd values the compiled passes take silently
@FUZZ
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(0, 40),
    n_gr=st.integers(0, 3),
    flag_kind=st.sampled_from(["bool", "float"]),
    v_max=st.sampled_from([10.0, 0.0, 3.7]),
    v_as=st.sampled_from([0.5, 0.0]),
)
def test_command_values(seed, n, n_gr, flag_kind, v_max, v_as):
    """NaN, infinities, -0.0, the bounds; stale, future and missing setpoints, modes other than
    GUIDED, effector bits of this tick or another."""
    g = np.random.default_rng(seed)

    def flag():
        return g.random(n) < 0.5 if flag_kind == "bool" else values(g, n, 1.0)

    angle = values(g, n, 4.0)
    actions = codec.ActionColumns(
        values(g, n, 1.0),
        np.sin(angle),
        np.cos(angle),
        values(g, n, 1.0),
        values(g, n, 1.0),
        flag(),
        flag(),
        flag(),
        flag(),
        flag(),
        values(g, n_gr, 1.0),
    )
    _both(passes.command_fields, actions, v_max, v_as)
    _both(passes.roundtrip_fields, actions, v_max, v_as)
    wire = codec.CommandValues(
        values(g, n, 10.0),
        values(g, n, 10.0),
        values(g, n, 1.0),
        values(g, n, 1.0),
        g.integers(0, 256, n).astype(np.uint8),
        values(g, n_gr, 1.0),
    )
    _both(passes.action_fields, wire, v_max, v_as)
    autopilots = codec.AutopilotCommands(
        g.integers(5, 9, n).astype(np.int64),
        g.integers(0, 32, n).astype(np.uint8) & np.uint8(~codec.E_RADAR_ON & 0xFF),
        g.random(n) < 0.5,
        g.choice([codec.MODE_GUIDED, codec.MODE_RTL, codec.MODE_BRAKE], n).astype(np.int64),
        g.choice([-np.inf, 0.0, 0.5, 0.6, 0.7], n),
        g.choice([0.0, 0.1, 3.0], n),
        values(g, n, 10.0),
        values(g, n, 10.0),
        values(g, n, 1.0),
        values(g, n, 1.0),
    )
    _both(passes.vehicle_fields, autopilots, 7, 0.7, values(g, n_gr, 1.0), v_max, v_as)


# -- a tick's values ------------------------------------------------------------------------------------


def _view_codes() -> codec.ViewCodes:
    from sim_vehicles.ticks import GR_CODE, SLOT_BITS, SLOT_CODES, STATUS_BITS

    return codec.ViewCodes(STATUS_BITS, SLOT_BITS, SLOT_CODES, GR_CODE)


@settings(max_examples=30, deadline=None, derandomize=True)
@given(
    scenario=st.sampled_from(["decoy", "default", "overloaded"]),
    seed=st.integers(0, 10**6),
    ticks=st.integers(0, 5),
    scramble=st.booleans(),
)
def test_tick_values(scenario, seed, ticks, scramble):
    """A world's tick to the wire (``wire_values``, the batch) and back (the two links' views)."""
    from sim_vehicles.vehicles import wire_args, world_wire

    w, rewards, g = stepped_world(scenario, seed, ticks, scramble)
    world = wire_args(w)
    codes = _view_codes()
    cols, flags, endpoint_pos, endpoint, offsets, info = _both(passes.wire_values, world)
    _both(passes.ally_telemetry, world)
    _both(passes.quantise_detections, world, endpoint_pos)
    gr_active = w.detections.sensor_active[: w.n_gr]
    _both(passes.inproc_view, world, gr_active, codes)
    heads = codec.BatchHeads(
        w.tick,
        codec.tick_ms(w.tick, w.params.dt_s),
        -codec.FLIGHT_ALT_M,
        w.gr_heading_rad,
        np.asarray(gr_active, dtype=bool),
        np.asarray(rewards, dtype=np.float64),
    )
    fr = framer()
    _both(passes.tick_payloads, world, heads, codec.batch_fields(fr))
    if scramble:  # what a third-party vehicle could claim
        flags = g.integers(0, 256, flags.shape[0]).astype(np.uint8)
        gr_active = g.random(gr_active.shape[0]) < 0.5
    _both(passes.allies_view, cols[0], cols[1], cols[2], cols[3], cols[4], flags, codes.status_bits)
    bounds = np.searchsorted(endpoint * 4 + codec.info_slot(info), np.arange(endpoint_pos.shape[0] * 4 + 1))
    owner, lo, hi, _, _, _ = _both(
        passes.scan_layout, bounds, flags, codes.slot_bits, codes.slot_codes, gr_active, codes.gr_code, w.n_gr
    )
    _both(passes.scan_detections, lo, hi, endpoint, offsets, info, endpoint_pos, world.res_mm / 1000.0)
    # the MAVLink link's view from the payloads as they arrive (read-only records), with the
    # detections' slots in order and, as only a third party sends them, out of order
    allies, gr_pos, gr_active, det = world_wire(w, rewards)
    n = w.n_allies

    def received(mid, **fields):
        return np.frombuffer(codec.records(fr, mid, n, **fields).tobytes(), dtype=fr.spec(mid).dtype)

    lp = received(32, x=allies.north_m, y=allies.east_m, vx=allies.vn_m_s, vy=allies.ve_m_s)
    at, al = received(30, yaw=allies.yaw_rad), received(54001, eo_rad=allies.eo_rad, flags=allies.flags)
    telemetry = codec.AllyFields(lp["x"], lp["y"], lp["vx"], lp["vy"], at["yaw"], al["eo_rad"], al["flags"])
    dets, parts = codec.detection_records(w.tick, det)
    for reverse in (False, True):
        if reverse:
            for r in dets:
                c = int(r["count"])
                for name in ("dx", "dy", "info"):
                    r[name][:c] = r[name][:c][::-1].copy()
        got = _both(
            passes.wire_view,
            telemetry,
            gr_pos,
            gr_active,
            np.frombuffer(dets.tobytes(), dtype=codec.DET_DTYPE),
            parts,
            det.res_mm,
            codes,
        )
        assert got[0] or reverse


# -- a tick's messages round the wire with CUAS_KERNELS=0 ----------------------------------------------------


def round_trip_digest(scenario: str = "overloaded", seed: int = 5, ticks: int = 3) -> str:
    """A SHA-256 of every byte and value of a tick's messages round the wire: the swarm's batch
    framed, scanned and sorted by the ground station, its view of them (``wire_view``, and
    ``inproc_view``), the commands back, framed, scanned and read by the vehicles."""
    from sim_vehicles.vehicles import wire_args
    from sim_vehicles.world import AllyActions

    w, rewards, g = stepped_world(scenario, seed, ticks, False)
    h = hashlib.sha256()

    def add(*xs):
        for x in xs:
            h.update(x.tobytes() if isinstance(x, np.ndarray) else repr(x).encode())

    k = codec.framing_kernels()
    n, n_gr = w.n_allies, w.n_gr
    swarm = [framer(codec.SENSOR_SYSID_BASE + 1 + s) for s in range(n_gr)] + [framer(1 + i) for i in range(n)]
    gcs = framer(codec.GCS_SYSID)
    gr_active = w.detections.sensor_active[:n_gr]
    payload, endpoint, msgid, pstart, psize = codec.batch_payload(
        gcs, wire_args(w), w.tick, w.params.dt_s, w.gr_heading_rad, gr_active, rewards
    )
    buf, _, dgrams = codec.frame_batch(swarm, endpoint, msgid, payload, pstart, psize, 1400)
    burst = codec.scan_burst([buf[lo:hi] for lo, hi, _ in dgrams], [gcs] * len(dgrams))
    hot_ids = np.array([32, 30, 54001, 54000, 54002], dtype=np.int64)
    sizes = np.array([gcs.spec(int(m)).size for m in hot_ids], dtype=np.int64)
    tm = w.params.dt_s * 1000.0
    hot = codec.HotMessages(
        hot_ids,
        sizes,
        np.array([0, 0, gcs.spec(54001).dtype.fields["tick"][1], 0, 0]),
        np.array([tm, tm, 0.0, 0.0, 0.0]),
    )
    kind, order, hb, rows, row_at, tick = k.sort_burst(burst, np.ones(burst.start.shape[0], dtype=bool), hot)
    add(buf, *burst[1:], kind, order, hb, rows, row_at, tick, *k.senders(burst.sysid, kind >= 0, burst.ok))
    block = [
        np.frombuffer(rows[row_at[h] : row_at[h + 1]].tobytes(), dtype=gcs.spec(int(m)).dtype)
        for h, m in enumerate(hot_ids)
    ]
    lp, at, al, det, radars = block
    telemetry = codec.AllyFields(lp["x"], lp["y"], lp["vx"], lp["vy"], at["yaw"], al["eo_rad"], al["flags"])
    parts = np.concatenate((radars["det_parts"], al["det_parts"])).astype(np.int64)
    gr_pos = np.stack((radars["x"], radars["y"]), axis=1).astype(np.float64)
    res_mm = int(det["res_mm"][0]) if det.shape[0] else 100
    add(*k.wire_view(telemetry, gr_pos, radars["active"] > 0, det, parts, res_mm, _view_codes()))
    add(*k.inproc_view(wire_args(w), gr_active, _view_codes()))
    act = AllyActions.hold(n, max(n_gr, 1))
    act.speed_ratio[:], act.move_angle_rad[:] = g.random(n), g.uniform(-4, 4, n)
    wire = codec.command_wire(act, 12.0, 0.8)
    sp = codec.records(
        gcs, 84, n, target_system=np.arange(1, n + 1), vx=wire["vn"], vy=wire["ve"], yaw_rate=wire["yaw_rate"]
    )
    size = sp.dtype.itemsize
    cmd, _, cdg = codec.frame_batch(
        [gcs],
        np.zeros(n, dtype=np.int64),
        np.full(n, 84),
        sp.view(np.uint8),
        np.arange(n) * size,
        np.full(n, size),
        1400,
        group=np.arange(n),
    )
    got = codec.scan_burst([cmd[lo:hi] for lo, hi, _ in cdg], swarm[n_gr:])
    ids = np.array(COMMANDS, dtype=np.int64)
    commands = codec.OwnCommands(
        ids,
        np.array([0, 0, 1], dtype=np.int64),
        np.array([gcs.spec(m).dtype.fields["target_system"][1] for m in COMMANDS], dtype=np.int64),
    )
    own = k.own_commands(got, np.zeros(len(cdg), dtype=np.int64), np.arange(1, n + 1, dtype=np.int64), commands)
    back = k.gather_payloads(got.buf, got.start, got.plen, size).reshape(-1).view(sp.dtype)
    wire["vn"], wire["ve"], wire["yaw_rate"] = (
        back["vx"].astype(np.float64),
        back["vy"].astype(np.float64),
        back["yaw_rate"].astype(np.float64),
    )
    acts = codec.actions_from_wire(wire, 12.0, 0.8)
    add(
        cmd, own, back, *(getattr(acts, f) for f in vars(acts)), *vars(codec.roundtrip_actions(act, 12.0, 0.8)).values()
    )
    return h.hexdigest()


@pytest.mark.integration
def test_a_ticks_messages_round_the_wire_with_the_references():
    """``CUAS_KERNELS=0``: the same bytes and values as the compiled passes; every pass that ran
    ran its reference."""
    code = (
        "from sim_vehicles.protocol import passes; from tests.gcs.test_protocol_kernels import round_trip_digest; "
        "print(round_trip_digest()); used = [getattr(passes, n)._fn for n in passes.__all__]; "
        "print(sum(f is not None for f in used), sum(f is getattr(passes, n).reference for f, n in zip(used, passes.__all__)))"
    )
    env = {**os.environ, "CUAS_KERNELS": "0", "PYTHONPATH": str(ROOT)}
    out = subprocess.run([sys.executable, "-c", code], env=env, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    digest, ran, references = out.stdout.split()
    assert int(ran) >= 15 and references == ran
    assert digest == round_trip_digest()
