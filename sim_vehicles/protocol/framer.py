"""``Framer``: one endpoint's MAVLink 2 framing and parsing with ``struct`` and ``fastcrc``.

The frame layout is ``framing``'s docstring; pymavlink's ``MAVLink.pack`` and ``decode`` are the
reference (tests/gcs/test_fuzz_codec.py frames every message of the dialect both ways). The
per-tick messages are read as flat wire tuples or zero-padded payloads, everything else as
pymavlink message objects.
"""

from __future__ import annotations

import hashlib
import re
import struct

import numpy as np

from sim_vehicles.protocol.dialect import dialect


class _Spec:
    """What the fast path needs of one message class: its struct, CRC extra, field layout."""

    __slots__ = ("cls", "msgid", "struct", "crc_extra", "size", "layout", "flat", "names", "perm", "_dtype")

    def __init__(self, cls) -> None:
        self.cls = cls
        self.msgid = cls.id
        self.struct = cls.unpacker
        self.crc_extra = bytes([cls.crc_extra])
        self.size = cls.unpacker.size
        lengths = cls.lengths
        starts = [sum(lengths[:o]) for o in range(len(lengths))]
        # declared field i -> (start in the flat wire tuple, length; 1 = scalar)
        self.layout = [(starts[o], lengths[o], lengths[o] > 1) for o in cls.orders]
        self.flat = sum(lengths)
        self.names = list(cls.fieldnames)
        self._dtype = None
        # no numeric arrays: the wire tuple is a permutation of the declared values
        self.perm = None
        if all(length == 1 for length in lengths) and "s" not in cls.unpacker.format:
            inv = [0] * len(cls.orders)
            for i, o in enumerate(cls.orders):
                inv[o] = i
            self.perm = inv

    def index(self, name: str) -> int:
        return self.layout[self.names.index(name)][0]

    @property
    def dtype(self) -> np.dtype:
        """The payload as a numpy record in wire order (fields named as in the dialect)."""
        if self._dtype is None:
            tokens = re.findall(r"(\d*)([a-zA-Z?])", self.struct.format.lstrip("<"))
            fields = []
            for name, (count, char) in zip(self.cls.ordered_fieldnames, tokens):
                k = int(count) if count else 1
                if char == "s":
                    fields.append((name, f"S{k}"))
                else:
                    base = "<" + _NUMPY_OF_STRUCT[char]
                    fields.append((name, base, (k,)) if k > 1 else (name, base))
            dt = np.dtype(fields)
            if dt.itemsize != self.size:
                raise AssertionError(
                    f"message {self.msgid}: record of {dt.itemsize} bytes for a {self.size}-byte payload"
                )
            self._dtype = dt
        return self._dtype


_NUMPY_OF_STRUCT = {
    "B": "u1",
    "b": "i1",
    "H": "u2",
    "h": "i2",
    "I": "u4",
    "i": "i4",
    "Q": "u8",
    "q": "i8",
    "f": "f4",
    "d": "f8",
    "c": "S1",
}


class Framer:
    """Fast MAVLink 2 framing for one endpoint: struct and fastcrc instead of pymavlink's parser.

    It shares the sequence number and the signing state (key, timestamp, replay window) with the
    endpoint's pymavlink object ``mav``. ``parse`` returns, per packet, ``(msgid, sysid, compid,
    value)`` where ``value`` is the flat wire-order tuple for the ids in ``raw_ids`` (the per-tick
    hot path, read with ``spec(msgid).index(name)``) and a pymavlink message for every other id.
    """

    _HDR = struct.Struct("<BBBBBBBHB")
    _SIGN = struct.Struct("<BQ")

    def __init__(self, mav, raw_ids: tuple[int, ...] = (), payload_ids: tuple[int, ...] = ()) -> None:
        from fastcrc import crc16

        d = dialect()
        self.mav = mav
        self.crc = crc16.mcrf4xx
        self.specs: dict[int, _Spec] = {}
        self.raw_ids = frozenset(raw_ids)
        self.payload_ids = frozenset(payload_ids)  # returned as the zero-padded payload bytes
        # what ``parse`` returns for the hot ids: 1 the wire tuple, 2 the payload (``value_at``)
        self._hot = {**{m: 1 for m in self.raw_ids}, **{m: 2 for m in self.payload_ids}}
        self.plain = d.MAVLink(None)  # decodes what is not on the hot path (signature checked here)
        self.plain.robust_parsing = True
        self.map = d.mavlink_map
        self.rejected = 0  # unsigned or wrongly signed, with a key
        self.bad = 0

    def spec(self, msgid: int) -> _Spec:
        s = self.specs.get(msgid)
        if s is None:
            s = self.specs[msgid] = _Spec(self.map[msgid])
        return s

    # -- packing -----------------------------------------------------------------------------

    def encode(self, msgid: int, *declared) -> bytes:
        """Frame a message from its field values in declaration order (arrays as sequences)."""
        sp = self.specs.get(msgid) or self.spec(msgid)
        if sp.perm is not None:
            return self._frame(sp, sp.struct.pack(*[declared[j] for j in sp.perm]))
        flat = [0] * sp.flat
        for (start, length, is_array), v in zip(sp.layout, declared):
            if is_array and not isinstance(v, (bytes, str)):
                flat[start : start + length] = v
            else:
                flat[start] = v.encode() if isinstance(v, str) else v
        return self._frame(sp, sp.struct.pack(*flat))

    def frame(self, msgid: int, payload: bytes) -> bytes:
        """Frame a payload already in wire order (for example a row of ``detection_records``)."""
        return self._frame(self.specs.get(msgid) or self.spec(msgid), payload)

    def pack(self, msg) -> bytes:
        """Frame a pymavlink message object (its char fields as the bytes it was given)."""
        msgid = type(msg).id  # not ``msg.id``: some messages have a field called id
        sp = self.spec(msgid)
        return self.encode(
            msgid,
            *[getattr(msg, f"_{n}_raw", None) if hasattr(msg, f"_{n}_raw") else getattr(msg, n) for n in sp.names],
        )

    def _frame(self, sp: _Spec, payload: bytes) -> bytes:
        payload = payload.rstrip(b"\x00") or b"\x00"
        mav = self.mav
        signing = mav.signing
        sign = signing.sign_outgoing
        seq = mav.seq
        mav.seq = (seq + 1) & 0xFF
        hdr = self._HDR.pack(
            0xFD,
            len(payload),
            1 if sign else 0,
            0,
            seq,
            mav.srcSystem,
            mav.srcComponent,
            sp.msgid & 0xFFFF,
            sp.msgid >> 16,
        )
        body = hdr + payload
        crc = self.crc(sp.crc_extra, self.crc(body[1:], 0xFFFF))
        pkt = body + struct.pack("<H", crc)
        if sign:
            pkt += self._SIGN.pack(signing.link_id, signing.timestamp)[:7]
            signing.timestamp += 1
            pkt += hashlib.sha256(signing.secret_key + pkt).digest()[:6]
        return pkt

    # -- parsing -----------------------------------------------------------------------------

    def parse(self, data: bytes) -> tuple[list, int]:
        """Every packet of one datagram: ``([(msgid, sysid, compid, value), ...], bad packets)``."""
        out = []
        bad = 0
        n = len(data)
        i = 0
        key = self.mav.signing.secret_key
        crcf = self.crc
        unpack = self._HDR.unpack_from
        specs = self.specs
        while i < n:
            if data[i] != 0xFD:
                bad += 1
                j = data.find(b"\xfd", i + 1)
                if j < 0:
                    break
                i = j
                continue
            if i + 12 > n:
                bad += 1
                break
            _, plen, iflags, _, _, sysid, compid, lo, hi = unpack(data, i)
            signed = iflags & 1
            total = 12 + plen + (13 if signed else 0)
            if iflags & ~1 or i + total > n:
                bad += 1
                i += 1
                continue
            msgid = lo | hi << 16
            sp = specs.get(msgid)
            if sp is None:
                if msgid not in self.map:  # not in the dialect: cannot be checked, count it and resync
                    bad += 1
                    i += 1
                    continue
                sp = self.spec(msgid)
            end = i + 10 + plen
            if crcf(sp.crc_extra, crcf(data[i + 1 : end], 0xFFFF)) != data[end] | data[end + 1] << 8:
                bad += 1
                i += 1
                continue
            if key is not None and not self.accepts_signature(data, i, total, signed, sysid, compid):
                bad += 1
                i += total
                continue
            m = self.value_at(data, i, msgid, plen, total)
            if m is None:
                bad += 1
            else:
                out.append((msgid, sysid, compid, m))
            i += total
        self.bad += bad
        return out, bad

    def accepts_signature(self, data: bytes, i: int, total: int, signed: int, sysid: int, compid: int) -> bool:
        """With a key: is the checked packet ``data[i:i + total]`` signed, correctly and freshly
        (the replay window moves)? A rejected one is counted in ``rejected``."""
        if signed and self.mav.check_signature(bytearray(data[i : i + total]), sysid, compid):
            return True
        self.rejected += 1
        return False

    def value_at(self, data: bytes, i: int, msgid: int, plen: int, total: int):
        """The value ``parse`` gives for the checked packet ``data[i:i + total]``: the wire tuple
        for the raw ids, the zero-padded payload for the payload ids, else a pymavlink message;
        None if pymavlink cannot make sense of it."""
        kind = self._hot.get(msgid)
        if kind is not None:
            sp = self.specs.get(msgid) or self.spec(msgid)
            payload = data[i + 10 : i + 10 + plen]
            size = sp.size
            if plen < size:
                payload += bytes(size - plen)
            elif plen > size:
                payload = payload[:size]
            return payload if kind == 2 else sp.struct.unpack(payload)
        try:
            return self.plain.decode(bytearray(data[i : i + total]))
        except Exception:  # a packet pymavlink cannot make sense of: never a crash
            return None


def records(fr: Framer, msgid: int, n: int, **columns) -> np.ndarray:
    """``n`` payloads of message ``msgid`` as a wire-order record array, fields set by name
    (scalars or length-``n`` columns; fields not given are zero). ``frame_batch`` frames them."""
    rec = np.zeros(n, dtype=fr.spec(msgid).dtype)
    for name, col in columns.items():
        rec[name] = col
    return rec
