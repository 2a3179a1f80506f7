"""The codec's bulk passes against what they replaced: per-packet framing and the array formulas.

``codec.frame_batch`` must give, packet for packet, the bytes of ``Framer.frame`` called one
packet at a time (sequence numbers, trailing-zero truncation, CRC), unsigned and signed, and
group them into the datagrams the senders built; the parser must read them back. A tick's values
(the commands, ``world_wire``, ``tick_data_from_wire``, the swarm's batch) are held to numpy
formulations of the codec's formulas written here, independently of the passes' references.
"""

from __future__ import annotations

import dataclasses
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim_vehicles.protocol import codec
from tests.gcs._protocol_cases import FUZZ, KEY, framer, same, stepped_world, values

HOT = (32, 30, 54000, 54001, 54002, 54006, 84, 54003)


def _payload(draw_bytes: bytes, size: int) -> bytes:
    return (draw_bytes * (size // max(len(draw_bytes), 1) + 1))[:size] if draw_bytes else bytes(size)


packets = st.lists(
    st.tuples(
        st.sampled_from(HOT + (0, 1, 33, 76, 77, 22)), st.integers(0, 3), st.binary(max_size=40), st.integers(0, 60)
    ),
    min_size=1,
    max_size=40,
)


@FUZZ
@given(packets, st.integers(0, 255), st.booleans())
def test_frame_batch_gives_the_bytes_of_framing_one_by_one(pk, seq0, signed):
    key = KEY if signed else None
    a = [framer(s + 1, key) for s in range(4)]
    b = [framer(s + 1, key) for s in range(4)]
    now = codec.signing_timestamp()
    for f in a + b:
        f.mav.seq = seq0
        if key:
            f.mav.signing.timestamp = now
    pk = sorted(pk, key=lambda t: t[1])  # the batch is grouped by endpoint
    payloads, starts, sizes = [], [], []
    at = 0
    for mid, _, body, zeros in pk:
        size = a[0].spec(mid).size
        p = bytearray(_payload(body, size))
        if zeros:  # trailing zeros, down to an all-zero payload
            p[max(0, size - zeros) :] = bytes(min(zeros, size))
        payloads.append(bytes(p))
        starts.append(at)
        sizes.append(size)
        at += size
    buf, bounds, dgrams = codec.frame_batch(
        a, [t[1] for t in pk], [t[0] for t in pk], np.frombuffer(b"".join(payloads), dtype=np.uint8), starts, sizes, 300
    )
    one = [b[e].frame(mid, p) for (mid, e, _, _), p in zip(pk, payloads)]
    assert [buf[bounds[k] : bounds[k + 1]] for k in range(len(pk))] == one
    assert [f.mav.seq for f in a] == [f.mav.seq for f in b]
    # datagrams: the greedy grouping of the senders (MAX_DATAGRAM-like limit of 300 here)
    expect, cur, cur_ep = [], b"", None
    for (_, e, _, _), p in zip(pk, one):
        if cur and (e != cur_ep or len(cur) + len(p) > 300):
            expect.append((cur, cur_ep))
            cur = b""
        cur, cur_ep = cur + p, e
    expect.append((cur, cur_ep))
    assert [(buf[lo:hi], e) for lo, hi, e in dgrams] == expect
    reader = framer(9, key)
    got = [item for lo, hi, _ in dgrams for item in reader.parse(buf[lo:hi])[0]]
    assert [(m, s) for m, s, _, _ in got] == [(mid, e + 1) for mid, e, _, _ in pk] and reader.bad == 0


def test_records_are_the_struct_layout():
    f = framer()
    for mid in f.map:
        sp = f.spec(mid)
        assert sp.dtype.itemsize == sp.size
    rec = codec.records(f, 32, 2, time_boot_ms=[5, 6], x=[1.5, -2.0], vz=0.25)
    assert rec[1].tobytes() == struct.pack("<Iffffff", 6, -2.0, 0, 0, 0, 0, 0.25)


@FUZZ
@given(st.lists(st.integers(0, 130), min_size=1, max_size=12), st.integers(0, 2**32 - 1), st.booleans())
def test_detections_cross_the_wire_and_back(counts, seed, damage):
    # detection_records splits each endpoint's detections into parts of DET_PER_MSG;
    # detections_from_payloads gives them back in order, with each endpoint's count
    rng = np.random.default_rng(seed)
    k = sum(counts)
    det = codec.DetWire(
        res_mm=137,
        endpoint=np.repeat(np.arange(len(counts)), counts),
        offsets=rng.integers(-32767, 32768, (k, 2)).astype(np.int16),
        info=rng.integers(0, 256, k).astype(np.uint8),
        bounds=np.concatenate(([0], np.cumsum(counts))).astype(np.int64),
    )
    rec, parts = codec.detection_records(7, det)
    if damage and len(rec):  # a count beyond the message's room is read as the room
        rec["count"][rng.integers(len(rec))] = 255
    payloads = [r.tobytes() for r in rec]
    res, offsets, info, rows = codec.detections_from_payloads(payloads, parts.tolist())
    assert rows.sum() == offsets.shape[0] == info.shape[0]
    if not damage:
        assert res == 137 or not payloads
        assert np.array_equal(offsets, det.offsets) and np.array_equal(info, det.info)
        assert rows.tolist() == counts


# -- the command values (codec.command_wire, codec.actions_from_wire) ---------------------------


def _actions(g, n, n_gr, flag_kind):
    from sim_vehicles.world import AllyActions

    def flag():
        return g.random(n) < 0.5 if flag_kind == "bool" else values(g, n, 1.0)

    return AllyActions(
        speed_ratio=values(g, n, 1.0),
        move_angle_rad=values(g, n, 4.0),
        heading_rate=values(g, n, 1.0),
        eo_rate=values(g, n, 1.0),
        radar_on=flag(),
        emp=flag(),
        jam=flag(),
        spoof=flag(),
        hack=flag(),
        gr_rate=values(g, n_gr, 1.0),
    )


def _command_wire_arrays(actions, v_max, v_as):
    """``codec.command_wire`` as numpy code (the reference): the codec's formulas one by one."""
    act = actions.sanitized()
    vn, ve = codec.velocity_setpoint(act.speed_ratio, act.move_angle_rad, v_max)
    return {
        "vn": vn,
        "ve": ve,
        "yaw_rate": codec.f32(-act.heading_rate * v_as),
        "eo_rate": codec.f32(act.eo_rate),
        "flags": codec.effector_flags(act.radar_on, act.emp, act.jam, act.spoof, act.hack),
        "gr_rate": codec.f32(act.gr_rate),
    }


def _actions_from_wire_arrays(wire, v_max, v_as):
    """``codec.actions_from_wire`` as numpy code (the reference)."""
    sr, angle = codec.setpoint_action(wire["vn"], wire["ve"], v_max)
    rate = -np.asarray(wire["yaw_rate"], dtype=np.float64) / v_as if v_as > 0 else np.zeros(len(sr))
    fl = np.asarray(wire["flags"], dtype=np.uint8)
    return dict(
        speed_ratio=sr,
        move_angle_rad=angle,
        heading_rate=np.clip(rate, -1.0, 1.0),
        eo_rate=np.clip(np.asarray(wire["eo_rate"], dtype=np.float64), -1.0, 1.0),
        radar_on=(fl & codec.E_RADAR_ON) > 0,
        emp=(fl & codec.E_EMP) > 0,
        jam=(fl & codec.E_JAM) > 0,
        spoof=(fl & codec.E_SPOOF) > 0,
        hack=(fl & codec.E_HACK) > 0,
        gr_rate=np.clip(np.asarray(wire["gr_rate"], dtype=np.float64), -1.0, 1.0),
    )


@FUZZ
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(0, 60),
    n_gr=st.integers(0, 3),
    flag_kind=st.sampled_from(["bool", "float"]),
    v_max=st.sampled_from([10.0, 0.0, 3.7]),
    v_as=st.sampled_from([0.5, 0.0]),
)
def test_command_values_are_the_codec_formulas(seed, n, n_gr, flag_kind, v_max, v_as):
    """NaN, infinities, -0.0, the bounds: the compiled passes give the formulas' values bit for
    bit, on the GCS's side (command_wire) and on the vehicles' (actions_from_wire), also for a
    wire carrying values our GCS would not send."""
    g = np.random.default_rng(seed)
    act = _actions(g, n, n_gr, flag_kind)
    wire, ref = codec.command_wire(act, v_max, 0.5), _command_wire_arrays(act, v_max, 0.5)
    assert wire.keys() == ref.keys()
    for k in wire:
        same(wire[k], ref[k])
    raw = {
        "vn": values(g, n, 10.0),
        "ve": values(g, n, 10.0),
        "yaw_rate": values(g, n, 1.0),
        "eo_rate": values(g, n, 1.0),
        "flags": g.integers(0, 256, n).astype(np.uint8),
        "gr_rate": values(g, n_gr, 1.0),
    }
    for w in (wire, raw):
        got, want = codec.actions_from_wire(w, v_max, v_as), _actions_from_wire_arrays(w, v_max, v_as)
        for k, v in want.items():
            same(getattr(got, k), v)
    # the in-process link's one call: the same as the two sides one after the other
    got, want = (
        codec.roundtrip_actions(act, v_max, v_as),
        _actions_from_wire_arrays(_command_wire_arrays(act, v_max, v_as), v_max, v_as),
    )
    for k, v in want.items():
        same(getattr(got, k), v)


# -- a tick's values (vehicles.world_wire, sim_vehicles.ticks.tick_data_from_wire) -------------------------


def _ally_wire_arrays(pos_m, vel_m_s, heading_rad, eo_rad, reward, functional, radar_on, emp_used, gcs_controlled):
    """``world_wire``'s telemetry and its status bits as numpy code (the reference)."""
    functional, radar_on = np.asarray(functional, dtype=bool), np.asarray(radar_on, dtype=bool)
    f = (
        functional * codec.A_FUNCTIONAL
        + radar_on * codec.A_RADAR_ON
        + np.asarray(emp_used, dtype=bool) * codec.A_EMP_USED
        + np.asarray(gcs_controlled, dtype=bool) * codec.A_GCS_CONTROLLED
    )
    f += (functional & radar_on) * codec.A_RADAR_ACTIVE + functional * (codec.A_EO_ACTIVE + codec.A_RF_ACTIVE)
    return codec.AllyWire(
        north_m=codec.f32(pos_m[:, 1]),
        east_m=codec.f32(pos_m[:, 0]),
        vn_m_s=codec.f32(vel_m_s[:, 1]),
        ve_m_s=codec.f32(vel_m_s[:, 0]),
        yaw_rad=codec.f32(codec.heading_to_yaw(heading_rad)),
        eo_rad=codec.f32(eo_rad),
        reward=np.asarray(reward, dtype=np.float64).copy(),
        flags=f.astype(np.uint8),
    )


def _det_wire_arrays(
    det_sensor, det_pos_m, det_payload, sensor_kind, sensor_owner, n_gr, n_allies, gr_pos, ally_pos, res_mm
):
    """``world_wire``'s detections as numpy code (the reference)."""
    det_sensor = np.asarray(det_sensor, dtype=np.int64)
    is_gr = det_sensor < n_gr
    endpoint = np.where(is_gr, det_sensor, n_gr + np.asarray(sensor_owner)[det_sensor])
    slot = np.where(is_gr, 0, np.asarray(sensor_kind)[det_sensor] - 1)
    spos = np.concatenate((gr_pos, ally_pos)).take(endpoint, axis=0)
    return codec.DetWire(
        res_mm=res_mm,
        endpoint=endpoint,
        offsets=codec.quantise_offsets(det_pos_m, spos, res_mm),
        info=codec.det_info(slot, det_payload),
        bounds=np.searchsorted(endpoint, np.arange(n_gr + n_allies + 1)),
    )


def _tick_data_arrays(tick, dt_s, allies, gr_pos_m, gr_active, det):
    """``tick_data_from_wire``'s allies and scans as numpy code (the reference): ``(pos, vel,
    heading, functional, radar_on, emp_used), (codes, sensor positions, lens, positions,
    payloads, sensor ids)``."""
    from sim_vehicles.scans import KIND_CODES
    from sim_vehicles.ticks import SLOT_BITS, SLOT_CODES, SLOT_KINDS

    n = allies.north_m.shape[0]
    n_gr = int(np.asarray(gr_pos_m).reshape(-1, 2).shape[0])
    pos = codec.wire_pos_local(allies)
    flags = allies.flags.astype(np.int64)
    view = (
        pos,
        codec.wire_vel_local(allies),
        codec.yaw_to_heading(allies.yaw_rad),
        (flags & codec.A_FUNCTIONAL) > 0,
        (flags & codec.A_RADAR_ON) > 0,
        (flags & codec.A_EMP_USED) > 0,
    )
    spos_all = np.concatenate((np.asarray(gr_pos_m, dtype=np.float64).reshape(-1, 2), pos))
    b = np.searchsorted(det.endpoint * 4 + codec.info_slot(det.info), np.arange((n_gr + n) * 4 + 1))
    gr = np.flatnonzero(np.asarray(gr_active, dtype=bool).reshape(n_gr)) if n_gr else np.zeros(0, dtype=np.int64)
    ally, slot = np.nonzero((flags[:, None] & SLOT_BITS[None, :]) > 0)
    owner = np.concatenate((gr, n_gr + ally))
    start = np.concatenate((4 * gr, 4 * (n_gr + ally) + slot))
    end = np.concatenate((4 * gr + 4, 4 * (n_gr + ally) + slot + 1))
    codes = np.concatenate((np.full(gr.size, KIND_CODES["ground_radar"], dtype=np.int64), SLOT_CODES[slot]))
    ids = [f"gr-{g + 1}" for g in gr.tolist()] + [
        f"{SLOT_KINDS[s][0]}-{i + 1}" for i, s in zip(ally.tolist(), slot.tolist())
    ]
    lo, hi = b[start], b[end]
    rows = np.concatenate([np.arange(a, z) for a, z in zip(lo, hi)] + [np.zeros(0, dtype=np.int64)])
    ep = det.endpoint[rows]
    fpos = codec.offsets_to_local(det.offsets[rows], spos_all[ep], det.res_mm)
    return view, (codes, spos_all.take(owner, axis=0), hi - lo, fpos, codec.info_payload(det.info[rows]), ids)


@settings(max_examples=40, deadline=None, derandomize=True)
@given(
    scenario=st.sampled_from(["decoy", "default", "overloaded"]),
    seed=st.integers(0, 10**6),
    ticks=st.integers(0, 6),
    scramble=st.booleans(),
)
def test_tick_values_are_the_array_code(scenario, seed, ticks, scramble):
    """A world's tick through ``world_wire`` and ``tick_data_from_wire`` (both links build what
    the GCS sees with them), against the numpy formulations, bit for bit; ``scramble`` sets
    random status bits and radar activity (what a third-party vehicle could claim)."""
    from sim_vehicles.ticks import tick_data_from_wire
    from sim_vehicles.vehicles import world_wire

    w, rewards, g = stepped_world(scenario, seed, ticks, scramble)
    aw, gr_pos, gr_active, dw = world_wire(w, rewards)
    a = w.allies
    ref = _ally_wire_arrays(
        a.pos_m, a.vel_m_s, a.heading_rad, a.eo_rad, rewards, a.functional, a.radar_on, a.emp_used, a.gcs_controlled
    )
    for k in vars(ref):
        same(getattr(aw, k), getattr(ref, k))
    det = w.detections
    dref = _det_wire_arrays(
        det.det_sensor,
        det.det_pos_m,
        det.det_payload,
        det.sensors.kind,
        det.sensors.owner,
        w.n_gr,
        w.n_allies,
        gr_pos,
        codec.wire_pos_local(aw),
        dw.res_mm,
    )
    for k in ("endpoint", "offsets", "info", "bounds"):
        same(getattr(dw, k), getattr(dref, k))
    # the in-process link's one compiled pass gives what these two give
    from sim_vehicles.inproc import InprocLink

    link = InprocLink(w.scenario)
    link.world = w
    one = link._data(1.5, rewards)
    two = tick_data_from_wire(
        w.tick,
        w.params.dt_s,
        aw,
        gr_pos,
        gr_active,
        dw,
        w.outcome,
        1.5,
        int((~w.enemies.functional).sum()),
        int((~w.allies.functional).sum()),
    )
    assert one.t_s == two.t_s and vars(one.status).keys() == vars(two.status).keys()
    for name, v in vars(two.status).items():
        if isinstance(v, np.ndarray):
            same(getattr(one.status, name), v)
        else:
            assert getattr(one.status, name) == v, name
    for name, v in vars(two.allies).items():
        same(getattr(one.allies, name), v)
    for got, want in zip(one.scans.flat, two.scans.flat):
        same(got, want)
    assert [s.sensor_id for s in one.scans] == [s.sensor_id for s in two.scans]
    if scramble:
        aw.flags = g.integers(0, 256, aw.flags.shape[0]).astype(np.uint8)
        gr_active = g.random(gr_active.shape[0]) < 0.5
    td = tick_data_from_wire(w.tick, 0.1, aw, gr_pos, gr_active, dw, None, 0.0, 0, 0)
    view, (codes, spos, lens, fpos, fpay, ids) = _tick_data_arrays(w.tick, 0.1, aw, gr_pos, gr_active, dw)
    v = td.allies
    for got, want in zip((v.pos_m, v.vel_m_s, v.heading_rad, v.functional, v.radar_on, v.emp_used), view):
        same(got, want)
    got_codes, got_spos, got_lens, got_fpos, got_fpay = td.scans.flat
    for got, want in zip((got_codes, got_spos, got_lens, got_fpos, got_fpay), (codes, spos, lens, fpos, fpay)):
        same(got, want)
    assert [s.sensor_id for s in td.scans] == ids


def _records_batch(w, rewards, fr):
    """The swarm's batch as it was built before its one pass (the reference): ``world_wire``,
    ``detection_records`` and one ``records`` array per message, joined block by block, and
    the packets endpoint by endpoint (a radar's head, an ally's three, then the endpoint's
    detection parts)."""
    from sim_vehicles.vehicles import world_wire

    allies, gr_pos, gr_active, det = world_wire(w, rewards)
    tick, n_gr, n = w.tick, w.n_gr, w.n_allies
    t_ms = codec.tick_ms(tick, w.params.dt_s)
    dets, parts = codec.detection_records(tick, det)
    blocks = [
        codec.records(
            fr,
            54002,
            n_gr,
            tick=tick,
            x=gr_pos[:, 0],
            y=gr_pos[:, 1],
            heading_rad=w.gr_heading_rad,
            active=gr_active,
            det_parts=parts[:n_gr],
        ),
        codec.records(
            fr,
            32,
            n,
            time_boot_ms=t_ms,
            x=allies.north_m,
            y=allies.east_m,
            z=-codec.FLIGHT_ALT_M,
            vx=allies.vn_m_s,
            vy=allies.ve_m_s,
        ),
        codec.records(fr, 30, n, time_boot_ms=t_ms, yaw=allies.yaw_rad),
        codec.records(
            fr,
            54001,
            n,
            tick=tick,
            eo_rad=allies.eo_rad,
            reward=allies.reward,
            flags=allies.flags,
            det_parts=parts[n_gr:],
        ),
        dets,
    ]
    at = np.cumsum([0] + [b.nbytes for b in blocks])
    ids = [54002, 32, 30, 54001, 54000]
    packets, det_row = [], 0
    for e in range(n_gr + n):
        heads = [(0, e)] if e < n_gr else [(1, e - n_gr), (2, e - n_gr), (3, e - n_gr)]
        for b, row in heads + [(4, None)] * int(parts[e]):
            if row is None:
                row, det_row = det_row, det_row + 1
            size = blocks[b].dtype.itemsize
            packets.append((e, ids[b], int(at[b]) + row * size, size))
    return np.concatenate([b.view(np.uint8).reshape(-1) for b in blocks]), packets


@settings(max_examples=40, deadline=None, derandomize=True)
@given(
    scenario=st.sampled_from(["decoy", "default", "overloaded"]),
    seed=st.integers(0, 10**6),
    ticks=st.integers(0, 6),
    scramble=st.booleans(),
)
def test_the_swarm_batch_is_the_records_of_world_wire(scenario, seed, ticks, scramble):
    """``codec.batch_payload``'s one pass gives the payloads and packets the swarm built from
    ``world_wire``'s values with ``records`` and ``detection_records``, byte for byte."""
    from sim_vehicles.vehicles import wire_args

    w, rewards, g = stepped_world(scenario, seed, ticks, scramble)
    if scramble:
        w.gr_heading_rad = g.uniform(-10, 10, w.n_gr)
        w.detections = dataclasses.replace(w.detections, sensor_active=g.random(len(w.detections.sensor_active)) < 0.5)
    fr = framer()
    want, packets = _records_batch(w, rewards, fr)
    payload, endpoint, msgid, pstart, psize = codec.batch_payload(
        fr, wire_args(w), w.tick, w.params.dt_s, w.gr_heading_rad, w.detections.sensor_active[: w.n_gr], rewards
    )
    assert payload.tobytes() == want.tobytes()
    assert list(zip(endpoint.tolist(), msgid.tolist(), pstart.tolist(), psize.tolist())) == packets


def test_a_command_wire_of_mismatched_arrays_is_refused():
    wire = {
        "vn": np.zeros(3),
        "ve": np.zeros(2),
        "yaw_rate": np.zeros(3),
        "eo_rate": np.zeros(3),
        "flags": np.zeros(3, dtype=np.uint8),
        "gr_rate": np.zeros(1),
    }
    with pytest.raises(ValueError, match="differ in shape"):
        codec.actions_from_wire(wire, 10.0, 0.5)


@FUZZ
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(0, 40), n_gr=st.integers(0, 3))
def test_vehicle_actions_are_the_array_code(seed, n, n_gr):
    """``vehicle_fields`` (``AllyAutopilots.actions``' wire values and what the vehicles
    make of them) against the array code it replaced: stale, future and missing setpoints,
    modes other than GUIDED, effector bits of this tick or another, any radar switch."""
    g = np.random.default_rng(seed)
    tick, t_s = 7, 0.7
    cmd_tick = g.integers(5, 9, n).astype(np.int64)
    fire = g.integers(0, 32, n).astype(np.uint8) & np.uint8(~codec.E_RADAR_ON & 0xFF)
    radar_on = g.random(n) < 0.5
    mode = g.choice([codec.MODE_GUIDED, codec.MODE_RTL, codec.MODE_BRAKE], n).astype(np.int64)
    sp_time = g.choice([-np.inf, 0.0, 0.5, 0.6, 0.7], n)
    timeout = g.choice([0.0, 0.1, 3.0], n)
    sp_vn, sp_ve, sp_yaw = values(g, n, 10.0), values(g, n, 10.0), values(g, n, 1.0)
    eo_rate, gr_rate = values(g, n, 1.0), values(g, n_gr, 1.0)
    autopilots = codec.AutopilotCommands(
        cmd_tick, fire, radar_on, mode, sp_time, timeout, sp_vn, sp_ve, sp_yaw, eo_rate
    )
    vn, ve, sr, rate, eo, fl, gr = codec.framing_kernels().vehicle_fields(autopilots, tick, t_s, gr_rate, 10.0, 0.5)
    fresh = (mode == codec.MODE_GUIDED) & (t_s - sp_time <= timeout)
    flags = np.where(cmd_tick == tick, fire, 0).astype(np.uint8) | (
        radar_on.astype(np.uint8) * np.uint8(codec.E_RADAR_ON)
    )
    wire = {
        "vn": np.where(fresh, sp_vn, 0.0),
        "ve": np.where(fresh, sp_ve, 0.0),
        "yaw_rate": np.where(fresh, sp_yaw, 0.0),
        "eo_rate": eo_rate.copy(),
        "flags": flags,
        "gr_rate": gr_rate,
    }
    want = _actions_from_wire_arrays(wire, 10.0, 0.5)
    same(vn, wire["vn"])
    same(ve, wire["ve"])
    got = dict(
        speed_ratio=sr,
        move_angle_rad=np.arctan2(vn, ve),
        heading_rate=rate,
        eo_rate=eo,
        radar_on=fl[0],
        emp=fl[1],
        jam=fl[2],
        spoof=fl[3],
        hack=fl[4],
        gr_rate=gr,
    )
    for k, v in want.items():
        same(got[k], v)


@pytest.mark.parametrize("msgid", [60000, 1 << 20, -1])
def test_frame_batch_refuses_a_message_outside_the_dialect(msgid):
    """An id the dialect does not have (or that does not fit the CRC table) has no CRC extra: an
    error, never a packet with a wrong CRC or a read past the table."""
    fr = framer()
    seq = fr.mav.seq
    with pytest.raises(ValueError, match="outside the dialect"):
        codec.frame_batch([fr], [0], [msgid], np.ones(8, dtype=np.uint8), [0], [8])
    assert fr.mav.seq == seq
