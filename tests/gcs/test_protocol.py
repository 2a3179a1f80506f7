"""The wire protocol: dialect generation into the cache, fast framing, unit conversions, signing."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim_vehicles.protocol import codec
from sim_vehicles.world import AllyActions

D = codec.dialect()
KEY = bytes(range(32))
HOT_IDS = (30, 32, 84, 54000, 54001, 54002, 54003, 54004, 54005, 54006, 54007)


@pytest.mark.integration
def test_dialect_is_generated_into_the_cache_not_the_package(tmp_path):
    code = (
        "from sim_vehicles.protocol import codec; m = codec.dialect(); print(m.__file__); "
        "print(m.MAVLINK_MSG_ID_CUAS_DETECTIONS, m.MAVLINK_MSG_ID_HEARTBEAT)"
    )
    env = {"HITL_CUAS_CACHE": str(tmp_path), "PATH": "/usr/bin:/bin"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    path, ids = out.stdout.strip().splitlines()
    assert path.startswith(str(tmp_path / "mavlink"))
    assert ids.split() == ["54000", "0"]
    assert out.stdout.count("\n") == 2  # mavgen's chatter does not reach stdout
    # a second import reuses the cache
    again = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=60)
    assert again.stdout == out.stdout


def test_dialect_includes_common_and_the_custom_messages():
    for name in ("HEARTBEAT", "SET_POSITION_TARGET_LOCAL_NED", "AUTOPILOT_VERSION", "CUAS_CLOCK", "CUAS_TRIAL_STATUS"):
        assert hasattr(D, f"MAVLINK_MSG_ID_{name}")
    assert D.MAV_CMD_CUAS_EFFECTOR == 42650


def _random_values(cls, rng):
    vals = []
    for name, t in zip(cls.fieldnames, cls.fieldtypes):
        n = dict(zip(cls.ordered_fieldnames, cls.array_lengths))[name]
        if t == "char":
            vals.append(bytes(rng.integers(97, 123, size=max(1, n - 1)).astype(np.uint8)))
            continue
        if t in ("float", "double"):
            draw = lambda: float(np.float32(rng.normal() * 100.0))  # noqa: E731
        else:
            bits = int("".join(c for c in t if c.isdigit()))
            lo, hi = (-(2 ** (bits - 1)), 2 ** (bits - 1) - 1) if not t.startswith("u") else (0, 2**bits - 1)
            draw = lambda lo=lo, hi=hi, bits=bits: (
                int(rng.integers(lo, hi, endpoint=True, dtype=np.int64)) if bits < 64 else int(rng.integers(0, 2**62))
            )  # noqa: E731
        vals.append([draw() for _ in range(n)] if n else draw())
    return vals


@pytest.mark.parametrize("msgid", HOT_IDS + (0, 1, 22, 33, 76, 77, 148, 242))
def test_framer_agrees_with_pymavlink(msgid):
    """Fast framing packs what pymavlink decodes, and parses what pymavlink packs."""
    rng = np.random.default_rng(msgid)
    cls = D.mavlink_map[msgid]
    tx = codec.Framer(codec.make_mav(7, 1))
    for _ in range(20):
        vals = _random_values(cls, rng)
        pkt = tx.encode(msgid, *vals)
        out, bad = codec.decode_datagram(codec.make_mav(255, 190), pkt)
        assert bad == 0 and len(out) == 1
        m = out[0]
        for name, v in zip(cls.fieldnames, vals):
            got = getattr(m, name)
            assert (got.encode() if isinstance(got, str) else got) == v, name
        rx = codec.Framer(codec.make_mav(255, 190), raw_ids=(msgid,))
        items, bad = rx.parse(codec.pack(codec.make_mav(7, 1), cls(*vals)))
        assert bad == 0 and items[0][:3] == (msgid, 7, 1)
        sp = rx.spec(msgid)
        for name, v in zip(cls.fieldnames, vals):
            k = sp.index(name)
            length = sp.layout[sp.names.index(name)][1]
            got = list(items[0][3][k : k + length]) if length > 1 else items[0][3][k]
            if isinstance(got, bytes):
                got = got.rstrip(b"\x00")
            assert got == v, name


def test_framer_signing_rejects_unsigned_wrong_key_and_replays():
    d = D
    hb = d.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)
    good = codec.Framer(codec.make_mav(255, 190, KEY))
    rx = codec.Framer(codec.make_mav(1, 1, KEY))
    pkt = good.pack(hb)
    assert pkt[2] & 1
    assert len(rx.parse(pkt)[0]) == 1
    assert rx.parse(pkt) == ([], 1)  # replay
    assert rx.parse(codec.Framer(codec.make_mav(255, 190)).pack(hb)) == ([], 1)  # unsigned
    assert rx.parse(codec.Framer(codec.make_mav(255, 190, bytes(32))).pack(hb)) == ([], 1)  # wrong key
    assert rx.rejected == 3
    assert rx.mav.replays == 1
    # a forged packet with a huge timestamp does not lock the real sender out
    forged = bytearray(good.pack(hb))
    forged[-12:-6] = (2**47).to_bytes(6, "little")
    assert rx.parse(bytes(forged)) == ([], 1)
    assert len(rx.parse(good.pack(hb))[0]) == 1


def test_malformed_datagrams_are_counted_not_raised():
    rx = codec.Framer(codec.make_mav(255, 190), raw_ids=(32,))
    good = codec.Framer(codec.make_mav(1, 1)).encode(32, 1000, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0)
    for junk in (b"", b"\x00" * 40, b"\xfd", good[:-3], good[:5] + b"\xff" + good[6:], bytes(range(256))):
        items, bad = rx.parse(junk)
        assert items == [] and (bad >= 1 or junk == b"")
    items, bad = rx.parse(b"\x01\x02" + good[:-1] + good)
    assert [i[0] for i in items] == [32] and bad >= 1


def test_signing_key_file(tmp_path):
    raw = tmp_path / "k.bin"
    raw.write_bytes(KEY)
    assert codec.load_signing_key(raw) == KEY
    hexf = tmp_path / "k.hex"
    hexf.write_text(KEY.hex() + "\n")
    assert codec.load_signing_key(hexf) == KEY
    short = tmp_path / "short"
    short.write_bytes(b"abc")
    with pytest.raises(codec.SigningError, match="expected 32 bytes"):
        codec.load_signing_key(short)
    with pytest.raises(codec.SigningError, match="cannot read"):
        codec.load_signing_key(tmp_path / "missing")


angles = st.floats(-10.0, 10.0, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(angles)
def test_heading_yaw_roundtrip(h):
    back = codec.yaw_to_heading(codec.heading_to_yaw(h))
    assert abs(math.remainder(float(back) - h, 2 * math.pi)) < 1e-9
    # east (0) is yaw +90 deg, north (pi/2) is yaw 0
    assert codec.heading_to_yaw(0.0) == pytest.approx(math.pi / 2)
    assert codec.heading_to_yaw(math.pi / 2) == pytest.approx(0.0)


@settings(max_examples=200, deadline=None)
@given(st.floats(0.0, 1.0), st.floats(-math.pi, math.pi))
def test_velocity_setpoint_maps_back_to_speed_ratio_and_angle(sr, angle):
    vn, ve = codec.velocity_setpoint(sr, angle, 10.0)
    sr2, a2 = codec.setpoint_action(vn, ve, 10.0)
    assert abs(float(sr2) - sr) < 1e-5
    if sr > 1e-3:
        assert abs(math.remainder(float(a2) - angle, 2 * math.pi)) < 1e-4
    # NED: moving east (angle 0) is +east velocity
    vn, ve = codec.velocity_setpoint(1.0, 0.0, 10.0)
    assert (float(vn), float(ve)) == pytest.approx((0.0, 10.0), abs=1e-6)


@settings(max_examples=100, deadline=None)
@given(st.floats(-5000, 5000), st.floats(-5000, 5000))
def test_geodetic_roundtrip(x, y):
    lat, lon = codec.local_to_geodetic([x, y])
    back = codec.geodetic_to_local(lat, lon)[0]
    assert back == pytest.approx([x, y], abs=1e-6)
    # 1e-7 degree (GLOBAL_POSITION_INT) is about 1 cm
    lat2, lon2 = codec.local_to_geodetic([x + 0.011, y + 0.011])
    assert int(round(lat2[0] * 1e7)) != int(round(lat[0] * 1e7)) or int(round(lon2[0] * 1e7)) != int(
        round(lon[0] * 1e7)
    )


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(st.floats(-3000, 3000), st.floats(-3000, 3000)), min_size=1, max_size=50))
def test_detection_offsets_within_half_a_unit(points):
    pts = np.asarray(points)
    norm = np.linalg.norm(pts, axis=1, keepdims=True)
    pts = np.where(norm > 3000.0, pts / np.maximum(norm, 1e-9) * 3000.0, pts)  # within the radar's range
    sensor = np.array([[2000.0, 3000.0]])
    res = codec.det_resolution_mm(3000.0)
    off = codec.quantise_offsets(pts + sensor, sensor, res)
    back = codec.offsets_to_local(off, sensor, res)
    assert np.abs(back - (pts + sensor)).max() <= res / 2000.0 + 1e-9
    assert 100 <= res <= 120  # 3000 m radars need a little more than 0.1 m per unit


def test_roundtrip_actions_sanitises_and_is_idempotent():
    a = AllyActions.hold(3, 1)
    a.speed_ratio = np.array([0.5, np.nan, 2.0])
    a.move_angle_rad = np.array([1.0, 0.2, -3.0])
    a.heading_rate = np.array([0.5, -1.0, np.inf])
    a.emp = np.array([True, False, True])
    r = codec.roundtrip_actions(a, 10.0, 0.2)
    assert np.all(np.isfinite(r.speed_ratio)) and r.speed_ratio[1] == 0.0 and r.speed_ratio[2] == pytest.approx(1.0)
    assert list(r.emp) == [True, False, True]
    r2 = codec.roundtrip_actions(r, 10.0, 0.2)
    assert np.array_equal(r.speed_ratio, r2.speed_ratio) and np.array_equal(r.move_angle_rad, r2.move_angle_rad)
