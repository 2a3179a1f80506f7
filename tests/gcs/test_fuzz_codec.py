"""Fuzzing the codec (``sim_vehicles.protocol.codec``): generated and mutated MAVLink 2 frames.

Both parsers of the codec are fuzzed: ``decode_datagram`` (pymavlink's parser, used by the red
link) and ``Framer.parse`` (the fast path the swarm and the GCS link use), the latter both with
pymavlink messages and with the raw wire tuples of its hot path.

- every message of the dialect (``cuas.xml`` + ``common.xml``) with random field values survives
  encode -> parse unchanged, unsigned and signed; ``Framer`` frames exactly as pymavlink does;
- random bytes, bit flips, truncations, insertions and splices of valid frames never raise out of
  a parser (their contract: bad packets are counted, never an exception), every damaged frame is
  counted as bad, and every frame left intact still decodes;
- with signing, frames signed with another key, unsigned frames and replays are rejected and counted.

Hypothesis runs derandomized (fixed examples), so a run is reproducible in CI.
"""

from __future__ import annotations

import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sim_vehicles.protocol import codec

D = codec.dialect()
CLASSES = sorted(D.mavlink_map.values(), key=lambda c: c.id)
KEY = bytes(range(32))
OTHER_KEY = bytes(range(1, 33))

INT_RANGES = {
    "int8_t": (-(2**7), 2**7 - 1),
    "uint8_t": (0, 2**8 - 1),
    "int16_t": (-(2**15), 2**15 - 1),
    "uint16_t": (0, 2**16 - 1),
    "int32_t": (-(2**31), 2**31 - 1),
    "uint32_t": (0, 2**32 - 1),
    "int64_t": (-(2**63), 2**63 - 1),
    "uint64_t": (0, 2**64 - 1),
}

FUZZ = settings(max_examples=100, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])


def _field_specs(cls) -> list[tuple[str, str, int]]:
    """(name, type, array length or 0) in constructor order."""
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths))
    return [(n, t, lengths[n]) for n, t in zip(cls.fieldnames, cls.fieldtypes)]


def _scalar(t: str):
    if t in INT_RANGES:
        lo, hi = INT_RANGES[t]
        return st.integers(lo, hi)
    if t == "float":
        return st.floats(width=32, allow_nan=True, allow_infinity=True)
    if t == "double":
        return st.floats(allow_nan=True, allow_infinity=True)
    raise AssertionError(f"unknown MAVLink type {t}")


def _value(t: str, n: int):
    if t == "char":
        return st.binary(max_size=max(n, 1)).map(lambda b: b.replace(b"\x00", b"a"))
    if n:
        return st.lists(_scalar(t), min_size=n, max_size=n)
    return _scalar(t)


@st.composite
def messages(draw, classes=CLASSES):
    cls = draw(st.sampled_from(classes))
    vals = {name: draw(_value(t, n)) for name, t, n in _field_specs(cls)}
    return cls, vals


def _same(t: str, sent, got) -> bool:
    if t == "char":
        return got == sent.decode("ascii", errors="replace") or got == sent.decode("utf-8", errors="replace")
    if isinstance(sent, list):
        return len(sent) == len(got) and all(_same(t, a, b) for a, b in zip(sent, got))
    if t in ("float", "double") and math.isnan(sent):
        return math.isnan(got)
    return sent == got


def _frame(cls, vals, mav) -> bytes:
    return codec.pack(mav, cls(**vals))


def _known(out: list) -> list:
    """The decoded messages of the dialect (pymavlink's MAVLink_unknown has an id below 0)."""
    return [g for g in out if g.msgid >= 0]


def _sender(key: bytes | None = None, sysid: int = 1, compid: int = 1):
    return codec.make_mav(sysid, compid, key)


def _receiver(key: bytes | None = None):
    """A receiving endpoint as both ends set it up: with a key, unsigned is refused and counted."""
    mav = codec.make_mav(codec.GCS_SYSID, codec.GCS_COMPID, key)
    if key is not None:
        mav.signing.allow_unsigned_callback = lambda m, msgid: False
    return mav


class Got:
    """One parsed packet, whichever parser produced it."""

    __slots__ = ("msgid", "src", "msg", "raw", "buf")

    def __init__(self, msgid, src, msg=None, raw=None) -> None:
        self.msgid, self.src, self.msg, self.raw = msgid, src, msg, raw
        self.buf = bytes(msg.get_msgbuf()) if msg is not None and msgid >= 0 else None


class Rx:
    """A receiving endpoint as both ends set it up, parsing with one of the codec's parsers."""

    def __init__(self, parser: str, key: bytes | None = None) -> None:
        self.parser = parser
        self.mav = _receiver(key)
        self.fr = None
        if parser == "framer":
            self.fr = codec.Framer(self.mav)
        elif parser == "framer-raw":
            self.fr = codec.Framer(self.mav, raw_ids=tuple(c.id for c in CLASSES))

    def __call__(self, data: bytes) -> tuple[list[Got], int]:
        if self.fr is None:
            out, bad = codec.decode_datagram(self.mav, data)
            return [Got(m.get_msgId(), (m.get_srcSystem(), m.get_srcComponent()), msg=m) for m in out], bad
        items, bad = self.fr.parse(data)
        return [Got(mid, (s, c), raw=v) if type(v) is tuple else Got(mid, (s, c), msg=v) for mid, s, c, v in items], bad

    @property
    def rejected(self) -> int:
        return self.fr.rejected if self.fr is not None else self.mav.signing.reject_count

    @property
    def replays(self) -> int:
        return getattr(self.mav, "replays", 0)


PARSERS = ("pymavlink", "framer", "framer-raw")
MSG_PARSERS = ("pymavlink", "framer")  # the ones that give back message objects (and their bytes)
per_parser = pytest.mark.parametrize("parser", PARSERS)
per_msg_parser = pytest.mark.parametrize("parser", MSG_PARSERS)


def test_every_message_of_the_dialect_is_covered():
    ids = {c.id for c in CLASSES}
    for mid in (0, 1, 11, 20, 21, 23, 30, 32, 33, 76, 77, 84, 148, 242, 246):  # the standard ones we use
        assert mid in ids
    assert set(range(54000, 54008)) <= ids  # the dialect's own


# -- round trips ----------------------------------------------------------------------------------


@per_parser
@FUZZ
@given(msg=messages())
def test_roundtrip_every_message_unsigned(parser, msg):
    cls, vals = msg
    buf = _frame(cls, vals, _sender())
    out, bad = Rx(parser)(buf)
    assert bad == 0 and len(out) == 1
    g = out[0]
    assert g.msgid == cls.id and g.src == (1, 1)
    if g.raw is not None:  # the hot path's flat wire tuple, read through the spec's layout
        sp = codec.Framer(_sender()).spec(cls.id)
        for (start, length, is_array), (name, t, _) in zip(sp.layout, _field_specs(cls)):
            v = g.raw[start] if not is_array or t == "char" else list(g.raw[start : start + length])
            if t == "char":
                v = v.split(b"\x00", 1)[0].decode("ascii", errors="replace")
            assert _same(t, vals[name], v), name
        return
    for name, t, _ in _field_specs(cls):
        assert _same(t, vals[name], getattr(g.msg, name)), name


@FUZZ
@given(messages(), st.booleans())
def test_framer_frames_exactly_as_pymavlink(msg, signed):
    """Byte for byte, sequence numbers and signatures included."""
    cls, vals = msg
    a, b = _sender(KEY if signed else None), _sender(KEY if signed else None)
    b.signing.timestamp = a.signing.timestamp
    fr = codec.Framer(b)
    for _ in range(2):  # sequence numbers and signing timestamps advance alike
        assert fr.pack(cls(**vals)) == _frame(cls, vals, a)


@pytest.mark.parametrize("name", ["STATUSTEXT", "BATTERY_STATUS", "DISTANCE_SENSOR"])
def test_framer_packs_messages_with_a_field_named_id(name):
    """For 17 messages of common.xml (STATUSTEXT, BATTERY_STATUS, DISTANCE_SENSOR, HIL_GPS, ...)
    ``msg.id`` is a field of the message, not its message id; ``Framer.pack`` used to look the
    message up by it and framed the wrong message or raised (found by the property above; fixed)."""
    cls = next(c for c in CLASSES if c.msgname == name)
    vals = {n: (b"x" if t == "char" else ([0] * k if k else 0)) for n, t, k in _field_specs(cls)}
    vals["id"] = 3
    msg = cls(**vals)
    assert codec.Framer(_sender()).pack(msg) == msg.pack(_sender())


def test_framer_pack_keeps_the_bytes_of_a_char_field():
    """pymavlink keeps a char field's bytes as given; ``Framer.pack`` used to re-encode the decoded
    str (non-ASCII bytes became U+FFFD) as UTF-8: STATUSTEXT b"caf\xe9" went out as
    b"caf\xef\xbf\xbd" (found by the property above; fixed)."""
    a, b = _sender(), _sender()
    msg = D.MAVLink_statustext_message(6, b"caf\xe9", 0, 0)
    assert codec.Framer(b).pack(msg) == msg.pack(a)


@per_parser
@FUZZ
@given(msg=messages(), sysid=st.integers(1, 254), compid=st.integers(0, 255))
def test_roundtrip_signed(parser, msg, sysid, compid):
    cls, vals = msg
    buf = _frame(cls, vals, _sender(KEY, sysid, compid))
    assert buf[2] & 1  # the signed flag
    out, bad = Rx(parser, KEY)(buf)
    assert bad == 0 and len(out) == 1
    assert out[0].msgid == cls.id and out[0].src == (sysid, compid)


@per_msg_parser
@FUZZ
@given(msgs=st.lists(messages(), min_size=1, max_size=8))
def test_several_frames_in_one_datagram(parser, msgs):
    tx = _sender()
    frames = [_frame(c, v, tx) for c, v in msgs]
    out, bad = Rx(parser)(b"".join(frames))
    assert bad == 0
    assert [g.buf for g in out] == frames


# -- bad input ---------------------------------------------------------------------------------------


@per_parser
@FUZZ
@given(data=st.binary(max_size=600))
def test_random_bytes_never_raise_and_are_counted(parser, data):
    out, bad = Rx(parser)(data)
    assert isinstance(bad, int) and bad >= 0
    if data and not out:
        assert bad >= 1  # nothing decoded from something: counted


@per_parser
@FUZZ
@given(tail=st.binary(min_size=1, max_size=300))
def test_random_bytes_after_a_stx_never_raise(parser, tail):
    """Junk that looks like the start of a MAVLink 2 frame (0xFD, plausible length and flags)."""
    rx = Rx(parser)
    for data in (b"\xfd" + tail, b"\xfd" + bytes([len(tail) % 256, 0, 0]) + tail, b"\xfe" + tail):
        out, bad = rx(data)
        if not out:
            assert bad >= 1


def _mutated(draw, frames: list[bytes]) -> tuple[bytes, set[int], bool]:
    """One mutation of a datagram made of ``frames``.

    Returns the new datagram, the indices of the frames it damaged or cut off, and whether the
    codec must count something bad (a damaged frame or junk bytes).
    """
    data = bytearray(b"".join(frames))
    starts = [0]
    for f in frames:
        starts.append(starts[-1] + len(f))
    kind = draw(st.sampled_from(["flip", "flips", "truncate", "insert", "delete", "overwrite"]))

    def frame_of(pos: int) -> int:
        return max(k for k in range(len(frames)) if starts[k] <= pos)

    def changed() -> set[int]:
        return {k for k in range(len(frames)) if bytes(data[starts[k] : starts[k + 1]]) != frames[k]}

    if kind in ("flip", "flips"):
        for _ in range(1 if kind == "flip" else draw(st.integers(2, 8))):
            data[draw(st.integers(0, len(data) - 1))] ^= 1 << draw(st.integers(0, 7))
        hit = changed()  # two flips of the same bit cancel out
        return bytes(data), hit, bool(hit)
    if kind == "truncate":
        cut = draw(st.integers(0, len(data) - 1))
        lost = {k for k in range(len(frames)) if starts[k + 1] > cut}
        return bytes(data[:cut]), lost, cut > starts[frame_of(cut)]
    pos = draw(st.integers(0, len(data) - 1))
    k = frame_of(pos)
    if kind == "insert":
        junk = draw(st.binary(min_size=1, max_size=20))
        return bytes(data[:pos] + junk + data[pos:]), (set() if pos == starts[k] else {k}), True
    if kind == "delete":
        end = min(pos + draw(st.integers(1, 20)), len(data))
        return bytes(data[:pos] + data[end:]), {frame_of(j) for j in range(pos, end)}, True
    junk = draw(st.binary(min_size=1, max_size=20))
    end = min(pos + len(junk), len(data))
    data[pos:end] = junk[: end - pos]
    hit = changed()
    return bytes(data), hit, bool(hit)


@per_msg_parser
@FUZZ
@given(msgs=st.lists(messages(), min_size=1, max_size=4), data=st.data())
def test_mutated_frames_never_raise_damage_is_counted_intact_frames_survive(parser, msgs, data):
    tx = _sender()
    frames = [_frame(c, v, tx) for c, v in msgs]
    buf, damaged, expect_bad = _mutated(data.draw, frames)
    out, bad = Rx(parser)(buf)
    # (a damaged frame whose message id became one the dialect does not know used to be passed on
    # or skipped whole, uncounted: test_unknown_message_id_is_counted pins that case)
    got = [g.buf for g in out]
    # nothing made up: every message decoded is one of the frames sent, unchanged
    for g in got:
        assert g in frames
    # every intact frame still decodes (a damaged neighbour costs only itself)
    for k, f in enumerate(frames):
        if k not in damaged:
            assert f in got
    # every damaged frame, and any junk, is counted
    if expect_bad:
        assert bad >= 1
    assert len(got) <= len(frames)


@per_parser
@FUZZ
@given(msg=messages(), keep=st.integers(0, 40))
def test_truncated_frame_is_counted_not_decoded(parser, msg, keep):
    cls, vals = msg
    buf = _frame(cls, vals, _sender())
    cut = buf[: min(keep, len(buf) - 1)]
    out, bad = Rx(parser)(cut)
    assert out == []
    assert (bad >= 1) == bool(cut)


# -- signing ------------------------------------------------------------------------------------------


@per_parser
@FUZZ
@given(msg=messages())
def test_wrong_key_and_unsigned_rejected_and_counted(parser, msg):
    cls, vals = msg
    rx = Rx(parser, KEY)
    for tx in (_sender(OTHER_KEY), _sender(None)):
        out, bad = rx(_frame(cls, vals, tx))
        assert _known(out) == [] and bad >= 1
    assert rx.rejected == 2


@per_parser
@FUZZ
@given(msg=messages(), pos=st.integers(0, 12))
def test_tampered_signature_rejected(parser, msg, pos):
    cls, vals = msg
    buf = bytearray(_frame(cls, vals, _sender(KEY)))
    buf[-13 + pos] ^= 0x01  # link id, timestamp or signature
    out, bad = Rx(parser, KEY)(bytes(buf))
    assert _known(out) == [] and bad >= 1


@per_parser
def test_replayed_signed_frame_is_rejected_and_counted(parser):
    tx = _sender(KEY)
    rx = Rx(parser, KEY)
    sp = D.MAVLink_set_position_target_local_ned_message(
        0, 1, 1, 1, 0b110111000111, 0, 0, 0, 5.0, 0.0, 0, 0, 0, 0, 0, 0
    )
    first = codec.pack(tx, sp)
    out, bad = rx(first)
    assert len(out) == 1 and bad == 0
    for _ in range(3):
        out, bad = rx(first)  # the very same bytes again
        assert _known(out) == [] and bad >= 1
    assert rx.replays == 3
    # a fresh frame from the same sender still goes through
    out, bad = rx(codec.pack(tx, sp))
    assert len(out) == 1 and bad == 0


@per_parser
def test_old_signed_frame_from_a_new_stream_is_rejected(parser):
    """A capture older than the replay window (60 s) from a stream the receiver never saw."""
    tx = _sender(KEY)
    tx.signing.timestamp -= 100 * 60 * 100_000  # 100 minutes ago
    out, bad = Rx(parser, KEY)(codec.pack(tx, D.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)))
    assert out == [] and bad >= 1


def test_bad_key_files(tmp_path):
    p = tmp_path / "k"
    p.write_bytes(b"short")
    with pytest.raises(codec.SigningError, match="32 bytes"):
        codec.load_signing_key(p)
    with pytest.raises(codec.SigningError, match="cannot read"):
        codec.load_signing_key(tmp_path / "missing")
    p.write_text(KEY.hex() + "\n")
    assert codec.load_signing_key(p) == KEY


@per_parser
def test_signed_header_mutation_counted_with_signing_on(parser):
    """Any single bit flip in a signed frame is refused by a signing endpoint."""
    tx = _sender(KEY)
    frame = codec.pack(tx, D.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
    flips = 0
    for pos in range(len(frame)):
        for bit in range(8):
            b = bytearray(frame)
            b[pos] ^= 1 << bit
            out, bad = Rx(parser, KEY)(bytes(b))
            assert _known(out) == [] and bad >= 1, (pos, bit)
            flips += 1
    assert flips == 8 * len(frame)


@per_parser
def test_all_single_bit_flips_of_an_unsigned_frame_are_caught(parser):
    frame = codec.pack(_sender(), D.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
    for pos in range(len(frame)):
        for bit in range(8):
            b = bytearray(frame)
            b[pos] ^= 1 << bit
            out, bad = Rx(parser)(bytes(b))
            assert _known(out) == [] and bad >= 1, (pos, bit)


def _unknown_id_frame(key: bytes | None) -> bytes:
    """A well-formed frame with a message id the dialect does not define (a bit flip in msgid does this)."""
    frame = bytearray(codec.pack(_sender(key), D.MAVLink_mission_item_reached_message(0)))
    assert frame[7:10] == bytes([46, 0, 0])
    frame[8] ^= 0x01  # msgid 46 -> 302, not in common.xml nor cuas.xml
    assert 302 not in D.mavlink_map
    return bytes(frame)


@per_parser
@pytest.mark.parametrize("key", [None, KEY], ids=["unsigned-endpoint", "signing-endpoint"])
def test_unknown_message_id_is_counted(parser, key):
    """A frame with an unknown message id cannot be CRC- or signature-checked: it must count as bad.

    pymavlink returns ``MAVLink_unknown`` for it before checking the CRC or the signature; both
    parsers used to pass it on (``decode_datagram``) or skip it whole (``Framer.parse``) without
    counting, so a corrupted frame, or an unsigned frame at a signing endpoint, went uncounted.
    Found by this fuzzing; fixed in the codec, kept as a regression test.
    """
    out, bad = Rx(parser, key)(_unknown_id_frame(None))
    assert _known(out) == []
    assert bad >= 1, f"unknown message id: decoded as {out!r}, bad={bad}"


@per_msg_parser
def test_a_corrupt_frame_does_not_swallow_the_next_intact_one(parser):
    """Two bytes cut from a HEARTBEAT: the bogus 12-byte 'frame' left at its start reads as an
    unknown message id; it used to be taken (pymavlink) or skipped (Framer) whole without a CRC
    check, its length running over the next frame's start, so the intact second HEARTBEAT was
    lost too (found by the mutation test above; fixed with the unknown-id resync)."""
    tx = _sender()
    hb = D.MAVLink_heartbeat_message(0, 0, 0, 0, 0, 0)
    f0, f1 = codec.pack(tx, hb), codec.pack(tx, hb)
    buf = f0[:1] + f0[3:] + f1
    out, bad = Rx(parser)(buf)
    assert bad >= 1
    assert [g.buf for g in _known(out)] == [f1]


@pytest.mark.parametrize("msgid", [32, 84, 54003])
def test_a_payload_longer_than_the_message_is_read_up_to_its_size(msgid):
    """MAVLink 2 lets a sender add extension fields this dialect does not know: the payload is then
    longer than the message's. pymavlink ignores the extra bytes; so do the Framer's hot paths
    (the wire tuple, the payload bytes) and its message path."""
    tx = codec.Framer(_sender(sysid=7))
    sp = tx.spec(msgid)
    payload = bytes((17 * k + 3) % 251 + 1 for k in range(sp.size))  # no zero to trim
    pkt = tx.frame(msgid, payload + b"\x05\x06\x07")
    assert pkt[1] == sp.size + 3
    out, bad = codec.decode_datagram(_receiver(), pkt)
    assert bad == 0 and [m.get_msgId() for m in out] == [msgid]
    ref = sp.struct.unpack(payload)
    for fr, want in (
        (codec.Framer(_receiver(), raw_ids=(msgid,)), ref),
        (codec.Framer(_receiver(), payload_ids=(msgid,)), payload),
    ):
        items, bad = fr.parse(pkt)
        assert bad == 0 and [(i[0], i[1]) for i in items] == [(msgid, 7)]
        assert items[0][3] == want
    items, bad = codec.Framer(_receiver()).parse(pkt)
    assert (
        bad == 0 and bytes(items[0][3].get_msgbuf())[10 : 10 + sp.size] == bytes(out[0].get_msgbuf())[10 : 10 + sp.size]
    )
