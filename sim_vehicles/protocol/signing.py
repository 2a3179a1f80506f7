"""Endpoints of the dialect: pymavlink's ``MAVLink`` objects, MAVLink 2 signing, and pymavlink's
own decoder for a datagram (the reference the fast framer is tested against).

A signed packet carries 13 more bytes after its CRC: link id, a 48-bit timestamp (10 us units
since 2015-01-01) and the first 6 bytes of SHA-256(key + the packet up to there). An endpoint
with a key signs what it packs and accepts only correctly signed, fresh packets: the signature
is checked before the replay window of its stream (link, sysid, compid) moves.
"""

from __future__ import annotations

import hashlib
import os
import struct
import time
from pathlib import Path

from sim_vehicles.protocol.dialect import dialect


class SigningError(ValueError):
    """The signing key file is unusable."""


def load_signing_key(path: str | os.PathLike) -> bytes:
    """A 32-byte MAVLink 2 signing key from a file (raw 32 bytes, or 64 hex digits)."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise SigningError(f"signing key {p}: cannot read ({exc.strerror})") from None
    if len(data) != 32:
        text = data.strip()
        try:
            if len(text) == 64:
                return bytes.fromhex(text.decode("ascii"))
        except (ValueError, UnicodeDecodeError):
            pass
        raise SigningError(f"signing key {p}: expected 32 bytes (or 64 hex digits), got {len(data)} bytes")
    return data


def signing_timestamp() -> int:
    """MAVLink 2 signing time: 10 us units since 2015-01-01."""
    return int((time.time() - 1420070400) * 100000)


def make_mav(src_system: int, src_component: int, key: bytes | None = None, link_id: int = 0):
    """A pymavlink ``MAVLink`` object of the dialect for one local endpoint.

    With ``key`` it signs what it packs and accepts only correctly signed, fresh messages.
    """
    mav = _mav_class()(None, srcSystem=src_system, srcComponent=src_component)
    mav.robust_parsing = True
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.link_id = link_id
        mav.signing.timestamp = signing_timestamp()
    return mav


_MAV_CLASS = None


def _mav_class():
    global _MAV_CLASS
    if _MAV_CLASS is None:
        d = dialect()

        class Mav(d.MAVLink):
            """pymavlink's parser with the signature checked before the replay window moves."""

            def check_signature(self, msgbuf, srcSystem, srcComponent):  # noqa: N802, N803
                h = hashlib.new("sha256")
                h.update(self.signing.secret_key)
                h.update(msgbuf[:-6])
                if h.digest()[:6] != bytes(msgbuf[-6:]):
                    return False
                tlow, thigh = self.mav_sign_unpacker.unpack(msgbuf[-12:-6])
                timestamp = tlow + (thigh << 32)
                stream = (msgbuf[-13], srcSystem, srcComponent)
                last = self.signing.stream_timestamps.get(stream)
                if last is not None and timestamp <= last:
                    self.replays = getattr(self, "replays", 0) + 1
                    return False
                if last is None and timestamp + 6000 * 1000 < self.signing.timestamp:
                    return False
                self.signing.stream_timestamps[stream] = timestamp
                self.signing.timestamp = max(self.signing.timestamp, timestamp)
                return True

        _MAV_CLASS = Mav
    return _MAV_CLASS


def pack(mav, msg) -> bytes:
    """Frame ``msg`` from the endpoint ``mav`` (advances its sequence number)."""
    buf = msg.pack(mav)
    mav.seq = (mav.seq + 1) & 0xFF
    return buf


_HDR = struct.Struct("<BBB")


def decode_datagram(mav, data: bytes) -> tuple[list, int]:
    """Every MAVLink 2 packet of one UDP datagram: (messages, number of bad packets).

    A datagram is parsed on its own (no bytes carried over to the next one), so a malformed or
    truncated datagram costs only itself. Bad CRC, bad signature, unknown framing: counted.
    """
    out = []
    bad = 0
    n = len(data)
    i = 0
    decode = mav.decode
    MAVError = _mav_error()
    while i < n:
        if data[i] != 0xFD:
            bad += 1
            j = data.find(b"\xfd", i + 1)
            if j < 0:
                break
            i = j
            continue
        if i + 10 > n:
            bad += 1
            break
        _, plen, iflags = _HDR.unpack_from(data, i)
        total = 12 + plen + (13 if iflags & 1 else 0)
        if iflags & ~1 or i + total > n:
            bad += 1
            i += 1
            continue
        try:
            m = decode(bytearray(data[i : i + total]))
        except MAVError:
            bad += 1
            i += 1
            continue
        except Exception:  # a packet pymavlink cannot make sense of: never a crash
            bad += 1
            i += 1
            continue
        if m.get_msgId() < 0:  # MAVLink_unknown: unchecked (no CRC extra), so resync byte by byte
            bad += 1
            i += 1
            continue
        i += total
        out.append(m)
    return out, bad


_MAVERROR = None


def _mav_error():
    global _MAVERROR
    if _MAVERROR is None:
        _MAVERROR = dialect().MAVError
    return _MAVERROR
