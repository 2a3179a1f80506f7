"""The one codec both processes import: the generated dialect, framing, signing, and units.

The dialect ``cuas.xml`` (which includes ``common.xml``) is generated with pymavlink's mavgen at
first use into ``~/.cache/hitl-cuas/mavlink/<hash>/`` (``$HITL_CUAS_CACHE`` overrides the root),
keyed by a hash of the XML files and the pymavlink version: never into git or site-packages.

Units change only here, at the MAVLink boundary. The world's local frame is x east, y north,
angles counter-clockwise from east; MAVLink's local frame is NED with yaw clockwise from north.
Every value that crosses the wire is rounded the way the wire rounds it (``float32`` fields,
``int16`` detection offsets), and the in-process link applies the very same functions, so one
seed gives bit-identical trajectories over both links.
"""

from __future__ import annotations

import fcntl
import hashlib
import importlib.util
import math
import os
import re
import struct
import sys
import tempfile
import time
import zlib
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import NamedTuple

import numpy as np

from sim_vehicles.geometry import columns
from sim_vehicles.protocol.records import DET_DTYPE, DET_PER_MSG
from sim_vehicles.world import AllyActions

XML_PATH = Path(__file__).with_name("cuas.xml")
GCS_SYSID = 255
GCS_COMPID = 190  # MAV_COMP_ID_MISSIONPLANNER
AUTOPILOT_COMPID = 1
SENSOR_SYSID_BASE = 200  # ground sensor k (0-based) is sysid 201 + k
CLOCK_SYSID = 250
PERIPHERAL_COMPID = 158  # MAV_COMP_ID_PERIPHERAL: ground radars
CLOCK_COMPID = 250  # MAV_COMP_ID_SYSTEM_CONTROL: the simulation clock
MAX_ALLIES = SENSOR_SYSID_BASE  # sysids 1..200 are ally vehicles

# a fixed geodetic origin for the local frame's (0, 0): ArduPilot SITL's default home (CMAC)
ORIGIN_LAT_DEG = -35.363261
ORIGIN_LON_DEG = 149.165230
ORIGIN_ALT_M = 584.0
FLIGHT_ALT_M = 50.0  # the world is 2-D: every drone flies at this height above home
EARTH_RADIUS_M = 6378137.0

ID_SCENARIO = 54008
SCENARIO_TEXT_PER_MSG = 180  # CUAS_SCENARIO.text
FLEET_PER_MSG = 30
OUTCOME_CODES = {None: 0, "success": 1, "defeat": 2, "timeout": 3}
OUTCOME_NAMES = {v: k for k, v in OUTCOME_CODES.items()}

# ArduCopter flight modes (HEARTBEAT custom_mode with MAV_AUTOPILOT_ARDUPILOTMEGA)
MODE_GUIDED, MODE_LOITER, MODE_RTL, MODE_BRAKE = 4, 5, 6, 17
MODE_NAMES = {MODE_GUIDED: "GUIDED", MODE_LOITER: "LOITER", MODE_RTL: "RTL", MODE_BRAKE: "BRAKE"}

# CUAS_ALLY_FLAGS / CUAS_EFFECTOR_FLAGS
A_FUNCTIONAL, A_RADAR_ON, A_EMP_USED, A_GCS_CONTROLLED = 1, 2, 4, 8
A_RADAR_ACTIVE, A_EO_ACTIVE, A_RF_ACTIVE = 16, 32, 64
E_RADAR_ON, E_EMP, E_JAM, E_SPOOF, E_HACK = 1, 2, 4, 8, 16


# -- the generated dialect -----------------------------------------------------------------


def cache_root() -> Path:
    return Path(os.environ.get("HITL_CUAS_CACHE") or Path.home() / ".cache" / "hitl-cuas") / "mavlink"


def _source_files() -> list[Path]:
    import pymavlink

    defs = Path(pymavlink.__file__).parent / "dialects" / "v20"
    return [XML_PATH] + [defs / f"{name}.xml" for name in ("common", "standard", "minimal")]


def dialect_hash() -> str:
    import pymavlink

    h = hashlib.sha256()
    h.update(getattr(pymavlink, "__version__", "").encode())
    for path in _source_files():
        h.update(path.name.encode())
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


def _generate(out_dir: Path) -> None:
    from pymavlink.generator import mavgen

    out_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix="gen-", dir=out_dir.parent))
    for src in _source_files():
        (tmp / src.name).write_bytes(src.read_bytes())
    opts = mavgen.Opts(str(tmp / "cuas"), wire_protocol="2.0", language="Python3", validate=False)
    import contextlib
    import io

    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        ok = mavgen.mavgen(opts, [str(tmp / "cuas.xml")])
    if ok is False or not (tmp / "cuas.py").exists():
        raise RuntimeError("mavgen failed to generate the cuas dialect")
    try:
        os.replace(tmp, out_dir)
    except OSError:  # another process won the race: use its copy
        pass


_DIALECT: ModuleType | None = None


def dialect() -> ModuleType:
    """The generated pymavlink module for ``cuas.xml`` (generated once, then imported)."""
    global _DIALECT
    if _DIALECT is not None:
        return _DIALECT
    key = dialect_hash()
    out_dir = cache_root() / key
    if not (out_dir / "cuas.py").exists():
        out_dir.parent.mkdir(parents=True, exist_ok=True)
        with open(out_dir.parent / ".lock", "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            if not (out_dir / "cuas.py").exists():
                _generate(out_dir)
    name = f"hitl_cuas_mavlink_{key}"
    spec = importlib.util.spec_from_file_location(name, out_dir / "cuas.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    _DIALECT = mod
    return mod


# -- endpoints: framing and signing ----------------------------------------------------------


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


# -- units at the boundary ---------------------------------------------------------------------


def f32(x) -> np.ndarray:
    """What a MAVLink ``float`` field keeps of ``x`` (as float64 again)."""
    return np.asarray(x, dtype=np.float64).astype(np.float32).astype(np.float64)


def wrap(angle):
    return (np.asarray(angle, dtype=np.float64) + math.pi) % (2.0 * math.pi) - math.pi


def heading_to_yaw(heading_rad):
    """Local heading (counter-clockwise from east) to NED yaw (clockwise from north)."""
    return wrap(math.pi / 2.0 - np.asarray(heading_rad, dtype=np.float64))


def yaw_to_heading(yaw_rad):
    return wrap(math.pi / 2.0 - np.asarray(yaw_rad, dtype=np.float64))


def tick_ms(tick: int, dt_s: float) -> int:
    """The vehicles' ``time_boot_ms``: the simulation clock, in ms (stamps a tick's messages)."""
    return int(round(tick * dt_s * 1000.0)) & 0xFFFFFFFF


@dataclass
class AllyWire:
    """The per-tick ally telemetry exactly as it crosses the wire (NED, float32-rounded)."""

    north_m: np.ndarray
    east_m: np.ndarray
    vn_m_s: np.ndarray
    ve_m_s: np.ndarray
    yaw_rad: np.ndarray
    eo_rad: np.ndarray
    reward: np.ndarray  # double on the wire
    flags: np.ndarray  # uint8

    def rows(self) -> tuple[list, ...]:
        """The columns as Python lists (what ``struct`` packs fastest)."""
        return (self.north_m.tolist(), self.east_m.tolist(), self.vn_m_s.tolist(), self.ve_m_s.tolist(),
                self.yaw_rad.tolist(), self.eo_rad.tolist(), self.reward.tolist(), self.flags.tolist())


ALLY_BITS = np.array([A_FUNCTIONAL, A_RADAR_ON, A_EMP_USED, A_GCS_CONTROLLED, A_RADAR_ACTIVE, A_EO_ACTIVE | A_RF_ACTIVE],
                      dtype=np.int64)


def wire_pos_local(w: AllyWire) -> np.ndarray:
    """(N, 2) local x east, y north of the wire's NED position."""
    return columns(w.east_m, w.north_m)


def wire_vel_local(w: AllyWire) -> np.ndarray:
    return columns(w.ve_m_s, w.vn_m_s)


def local_to_geodetic(pos_m) -> tuple[np.ndarray, np.ndarray]:
    """Flat-earth map of local metres to (lat_deg, lon_deg) around the fixed origin."""
    pos_m = np.asarray(pos_m, dtype=np.float64).reshape(-1, 2)
    lat = ORIGIN_LAT_DEG + np.degrees(pos_m[:, 1] / EARTH_RADIUS_M)
    lon = ORIGIN_LON_DEG + np.degrees(pos_m[:, 0] / (EARTH_RADIUS_M * math.cos(math.radians(ORIGIN_LAT_DEG))))
    return lat, lon


def geodetic_to_local(lat_deg, lon_deg) -> np.ndarray:
    y = np.radians(np.asarray(lat_deg, dtype=np.float64) - ORIGIN_LAT_DEG) * EARTH_RADIUS_M
    x = np.radians(np.asarray(lon_deg, dtype=np.float64) - ORIGIN_LON_DEG) * EARTH_RADIUS_M * math.cos(math.radians(ORIGIN_LAT_DEG))
    return np.stack((np.atleast_1d(x), np.atleast_1d(y)), axis=1)


# -- commands ------------------------------------------------------------------------------------


def velocity_setpoint(speed_ratio, move_angle_rad, v_max_m_s: float) -> tuple[np.ndarray, np.ndarray]:
    """The paper's (speed ratio, moving angle) as a NED velocity setpoint (vn, ve), float32."""
    sr = np.asarray(speed_ratio, dtype=np.float64)
    a = np.asarray(move_angle_rad, dtype=np.float64)
    speed = sr * v_max_m_s
    return f32(speed * np.sin(a)), f32(speed * np.cos(a))


def setpoint_action(vn_m_s, ve_m_s, v_max_m_s: float) -> tuple[np.ndarray, np.ndarray]:
    """A NED velocity setpoint as (speed ratio in [0, 1], moving angle); NaN is the caller's job."""
    vn = np.asarray(vn_m_s, dtype=np.float64)
    ve = np.asarray(ve_m_s, dtype=np.float64)
    speed = np.hypot(vn, ve)
    sr = np.clip(speed / v_max_m_s, 0.0, 1.0) if v_max_m_s > 0 else np.zeros_like(speed)
    return sr, np.arctan2(vn, ve)


def effector_flags(radar_on, emp, jam, spoof, hack) -> np.ndarray:
    b = [np.asarray(x, dtype=float) > 0.5 for x in (radar_on, emp, jam, spoof, hack)]
    return (b[0] * E_RADAR_ON + b[1] * E_EMP + b[2] * E_JAM + b[3] * E_SPOOF + b[4] * E_HACK).astype(np.uint8)


def command_wire(actions, v_max_m_s: float, v_as_max_rad_s: float) -> dict[str, np.ndarray]:
    """``AllyActions`` as the values our GCS puts on the wire (sanitised first: no NaN leaves):
    ``velocity_setpoint``, the yaw rate ``-u^heading v_as``, the EO and radar rates as float32
    keeps them and ``effector_flags``, in one compiled pass (``kernels.command_fields``)."""
    act = actions.sanitized()
    a = act.move_angle_rad
    vn, ve, yaw_rate, eo_rate, flags, gr_rate = framing_kernels().command_fields(
        act.speed_ratio, np.sin(a), np.cos(a), act.heading_rate, act.eo_rate, act.radar_on, act.emp, act.jam, act.spoof,
        act.hack, act.gr_rate, float(v_max_m_s), float(v_as_max_rad_s))
    return {"vn": vn, "ve": ve, "yaw_rate": yaw_rate, "eo_rate": eo_rate, "flags": flags, "gr_rate": gr_rate}




def vehicle_actions(vn, ve, sr, rate, eo, flags, gr):
    """The ``AllyActions`` of the vehicles' side from ``kernels.action_fields``' values (and the
    NED velocity ``vn, ve`` they came from: the moving angle is numpy's ``arctan2`` of it)."""
    return AllyActions(
        speed_ratio=sr, move_angle_rad=np.arctan2(vn, ve), heading_rate=rate, eo_rate=eo,
        radar_on=flags[0], emp=flags[1], jam=flags[2], spoof=flags[3], hack=flags[4], gr_rate=gr,
    )


def actions_from_wire(wire: dict[str, np.ndarray], v_max_m_s: float, v_as_max_rad_s: float):
    """What a vehicle makes of the wire values: the ``AllyActions`` the world is stepped with
    (``setpoint_action``, the heading rate ``-yaw_rate / v_as``, the rates clipped, the effector
    bits; one compiled pass, ``kernels.action_fields``, and numpy's ``arctan2``)."""
    f64 = np.float64
    cols = [np.asarray(wire[k], dtype=f64) for k in ("vn", "ve", "yaw_rate", "eo_rate")]
    flags = np.asarray(wire["flags"], dtype=np.uint8)
    if any(c.shape != flags.shape for c in cols) or flags.ndim != 1:
        raise ValueError(f"command wire: the per-vehicle arrays differ in shape ({', '.join(str(c.shape) for c in [*cols, flags])})")
    vn, ve = cols[0], cols[1]
    sr, rate, eo, fl, gr = framing_kernels().action_fields(
        vn, ve, cols[2], cols[3], flags, np.asarray(wire["gr_rate"], dtype=f64).reshape(-1), float(v_max_m_s),
        float(v_as_max_rad_s))
    return vehicle_actions(vn, ve, sr, rate, eo, fl, gr)


def roundtrip_actions(actions, v_max_m_s: float, v_as_max_rad_s: float):
    """The actions as they arrive at the vehicles after crossing the wire:
    ``actions_from_wire(command_wire(...))``, its two compiled passes in one call
    (``kernels.roundtrip_fields``; a test holds it to the two)."""
    act = actions.sanitized()
    a = act.move_angle_rad
    vn, ve, sr, rate, eo, fl, gr = framing_kernels().roundtrip_fields(
        act.speed_ratio, np.sin(a), np.cos(a), act.heading_rate, act.eo_rate, act.radar_on, act.emp, act.jam, act.spoof,
        act.hack, act.gr_rate, float(v_max_m_s), float(v_as_max_rad_s))
    return vehicle_actions(vn, ve, sr, rate, eo, fl, gr)


def fleet_roundtrip(vel_m_s) -> np.ndarray:
    """Red link: the attacker's (E, 2) local velocity command as the enemy vehicles receive it."""
    v = np.asarray(vel_m_s, dtype=np.float64).reshape(-1, 2)
    return f32(v)  # each element as a float keeps it


# -- detections ----------------------------------------------------------------------------------


def det_resolution_mm(max_range_m: float) -> int:
    """Length of one int16 unit of a detection offset: 0.1 m unless a sensor reaches further."""
    need = (max_range_m * 1.25 + 50.0) / 32767.0 * 1000.0
    return int(max(100, math.ceil(need)))


def quantise_offsets(det_pos_m, sensor_pos_m, res_mm: int) -> np.ndarray:
    """(K, 2) int16 offsets of detections from their sensors' (wire) positions."""
    rel = (np.asarray(det_pos_m, dtype=np.float64) - np.asarray(sensor_pos_m, dtype=np.float64)) * (1000.0 / res_mm)
    return np.clip(np.rint(rel), -32767, 32767).astype(np.int16)


def offsets_to_local(offsets, sensor_pos_m, res_mm: int) -> np.ndarray:
    return np.asarray(sensor_pos_m, dtype=np.float64) + np.asarray(offsets, dtype=np.float64) * (res_mm / 1000.0)


def det_info(slot, payload) -> np.ndarray:
    """Low nibble: sensor slot of the endpoint; high nibble: payload + 1 (0 = not identified)."""
    return ((np.asarray(payload, dtype=np.int64) + 1) << 4 | np.asarray(slot, dtype=np.int64)).astype(np.uint8)


def info_slot(info) -> np.ndarray:
    return np.asarray(info, dtype=np.int64) & 0x0F


def info_payload(info) -> np.ndarray:
    return (np.asarray(info, dtype=np.int64) >> 4) - 1


@dataclass
class DetWire:
    """One tick's detections as they cross the wire, grouped by endpoint.

    ``bounds[e]:bounds[e+1]`` are the rows of endpoint ``e`` (ground sensors first, then allies),
    in the sensor order of the world; ``offsets`` are relative to the sensor's wire position.
    Ground radar ``g`` is sensor row ``g``; ally ``i``'s radar, EO and RF are rows
    ``n_gr + 3 i + (0, 1, 2)`` and go in slots 0, 1, 2 of that ally's messages
    (``vehicles.world_wire`` computes them, ``kernels.quantise_detections``).
    """

    res_mm: int
    endpoint: np.ndarray  # (K,) endpoint index: ground sensor g -> g, ally i -> n_gr + i
    offsets: np.ndarray  # (K, 2) int16 (east, north)
    info: np.ndarray  # (K,) uint8
    bounds: np.ndarray  # (n_gr + N + 1,)


# -- fast framing ----------------------------------------------------------------------------------

_KERNELS: ModuleType | None = None
_CRC_EXTRA: np.ndarray | None = None


def framing_kernels() -> ModuleType:
    """``sim_vehicles.protocol.kernels`` (numba: imported on first use)."""
    global _KERNELS
    if _KERNELS is None:
        # deferred: numba and the compiled kernels load on first use
        from sim_vehicles.protocol import kernels

        _KERNELS = kernels
    return _KERNELS


def crc_extra_table() -> np.ndarray:
    """CRC extra of every message of the dialect by id (-1: not in the dialect)."""
    global _CRC_EXTRA
    if _CRC_EXTRA is None:
        t = np.full(1 << 16, -1, dtype=np.int64)
        for mid, cls in dialect().mavlink_map.items():
            if 0 <= mid < t.shape[0]:
                t[mid] = cls.crc_extra
        _CRC_EXTRA = t
    return _CRC_EXTRA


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
                raise AssertionError(f"message {self.msgid}: record of {dt.itemsize} bytes for a {self.size}-byte payload")
            self._dtype = dt
        return self._dtype


_NUMPY_OF_STRUCT = {"B": "u1", "b": "i1", "H": "u2", "h": "i2", "I": "u4", "i": "i4", "Q": "u8", "q": "i8",
                    "f": "f4", "d": "f8", "c": "S1"}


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
        return self.encode(msgid, *[getattr(msg, f"_{n}_raw", None) if hasattr(msg, f"_{n}_raw") else getattr(msg, n)
                                    for n in sp.names])

    def _frame(self, sp: _Spec, payload: bytes) -> bytes:
        payload = payload.rstrip(b"\x00") or b"\x00"
        mav = self.mav
        signing = mav.signing
        sign = signing.sign_outgoing
        seq = mav.seq
        mav.seq = (seq + 1) & 0xFF
        hdr = self._HDR.pack(0xFD, len(payload), 1 if sign else 0, 0, seq, mav.srcSystem, mav.srcComponent,
                             sp.msgid & 0xFFFF, sp.msgid >> 16)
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


class Burst(NamedTuple):
    """The packets of a burst of datagrams (``scan_burst``): per packet its place in ``blob``,
    header fields and datagram; ``ok`` where it passed every check; bad packets per datagram."""

    blob: bytes
    buf: np.ndarray
    start: np.ndarray
    plen: np.ndarray
    msgid: np.ndarray
    sysid: np.ndarray
    compid: np.ndarray
    signed: np.ndarray
    dgram: np.ndarray
    bad: np.ndarray
    ok: np.ndarray


def scan_burst(datagrams: list[bytes], framers: list[Framer]) -> Burst:
    """Every packet of ``datagrams`` found and checked in one compiled call (framing and CRC,
    the rules of ``Framer.parse``); then, for datagram ``d`` received by ``framers[d]`` with a
    signing key, the signatures in arrival order (that endpoint's replay window): a rejected
    packet is counted bad and on its framer, as ``parse`` counts it."""
    blob = b"".join(datagrams)
    bounds = np.zeros(len(datagrams) + 1, dtype=np.int64)
    np.cumsum([len(d) for d in datagrams], out=bounds[1:])
    buf = np.frombuffer(blob, dtype=np.uint8)
    start, plen, msgid, sysid, compid, signed, dgram, bad = framing_kernels().scan_datagrams(buf, bounds, crc_extra_table())
    ok = np.ones(start.shape[0], dtype=bool)
    if any(fr.mav.signing.secret_key is not None for fr in framers):
        for j, (i, p, sg, sy, co, d) in enumerate(zip(start.tolist(), plen.tolist(), signed.tolist(), sysid.tolist(),
                                                      compid.tolist(), dgram.tolist())):
            fr = framers[d]
            if fr.mav.signing.secret_key is not None and not fr.accepts_signature(blob, i, 25 + p, sg, sy, co):
                ok[j] = False
                bad[d] += 1
    return Burst(blob, buf, start, plen, msgid, sysid, compid, signed, dgram, bad, ok)


def records(fr: Framer, msgid: int, n: int, **columns) -> np.ndarray:
    """``n`` payloads of message ``msgid`` as a wire-order record array, fields set by name
    (scalars or length-``n`` columns; fields not given are zero). ``frame_batch`` frames them."""
    rec = np.zeros(n, dtype=fr.spec(msgid).dtype)
    for name, col in columns.items():
        rec[name] = col
    return rec


# the swarm's batch (``batch_payload``): its five messages and, in that order, the fields it sets
BATCH_FIELDS = (
    (54002, (("tick", "u4"), ("x", "f4"), ("y", "f4"), ("heading_rad", "f4"), ("active", "u1"), ("det_parts", "u1"))),
    (32, (("time_boot_ms", "u4"), ("x", "f4"), ("y", "f4"), ("z", "f4"), ("vx", "f4"), ("vy", "f4"))),
    (30, (("time_boot_ms", "u4"), ("yaw", "f4"))),
    (54001, (("tick", "u4"), ("eo_rad", "f4"), ("reward", "f8"), ("flags", "u1"), ("det_parts", "u1"))),
    (54000, (("tick", "u4"), ("res_mm", "u2"), ("dx", "i2"), ("dy", "i2"), ("part", "u1"), ("parts", "u1"),
             ("count", "u1"), ("info", "u1"))),
)
_BATCH_LAYOUT: tuple | None = None


def batch_fields(fr: Framer) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``BATCH_FIELDS`` as the dialect lays them out: each message's payload size, its fields'
    byte offsets (``(5, 8)``) and the message ids; a field of another type than the kernel
    writes is a dialect that does not match this code (an error)."""
    global _BATCH_LAYOUT
    if _BATCH_LAYOUT is None:
        size, at = np.zeros(5, dtype=np.int64), np.zeros((5, 8), dtype=np.int64)
        for b, (mid, fields) in enumerate(BATCH_FIELDS):
            dt = fr.spec(mid).dtype
            size[b] = dt.itemsize
            for f, (name, kind) in enumerate(fields):
                ftype, off = dt.fields[name][:2]
                if ftype.base != np.dtype("<" + kind) and ftype.base != np.dtype(kind):
                    raise AssertionError(f"message {mid}: field {name} is {ftype}, the batch writes {kind}")
                at[b, f] = off
        _BATCH_LAYOUT = (size, at, np.array([mid for mid, _ in BATCH_FIELDS], dtype=np.int64))
    return _BATCH_LAYOUT


def batch_payload(fr: Framer, args: tuple, tick: int, dt_s: float, gr_heading_rad, gr_active, ally_rewards) -> tuple:
    """A tick's batch in wire order (``kernels.batch_payload``), from ``vehicles.wire_args``:
    ``payload, endpoint, msgid, pstart, psize`` for ``frame_batch``. The same payloads as
    ``records`` of ``world_wire``'s values and ``detection_records`` (the test of the batch)."""
    size, at, ids = batch_fields(fr)
    return framing_kernels().batch_payload(
        *args, int(tick), tick_ms(tick, dt_s), -FLIGHT_ALT_M, np.asarray(gr_heading_rad, dtype=np.float64),
        np.asarray(gr_active, dtype=np.bool_), np.asarray(ally_rewards, dtype=np.float64), size, at, ids, DET_PER_MSG)


def frame_batch(framers: list[Framer], endpoint, msgid, payload, pstart, psize,
                max_datagram: int = 1400, group=None) -> tuple[bytes, list, list]:
    """Frame packet ``k`` (payload ``payload[pstart[k]:pstart[k] + psize[k]]`` in wire order,
    sent by ``framers[endpoint[k]]``) for all ``k`` at once, in order, each endpoint's sequence
    numbers advancing as if ``Framer.frame`` had been called packet by packet (the same bytes).
    Consecutive packets of one endpoint (or of one ``group``, a destination, when given) are
    grouped into datagrams of at most ``max_datagram`` bytes. Returns ``(buffer, packet bounds,
    [[lo, hi, endpoint or group] per datagram])``: packet ``k`` is ``buffer[bounds[k]:bounds[k +
    1]]``. One compiled call (``kernels.frame_datagrams``); signing endpoints are framed one
    packet at a time."""
    endpoint = np.ascontiguousarray(endpoint, dtype=np.int64)
    msgid = np.ascontiguousarray(msgid, dtype=np.int64)
    pstart = np.ascontiguousarray(pstart, dtype=np.int64)
    psize = np.ascontiguousarray(psize, dtype=np.int64)
    payload = np.ascontiguousarray(payload, dtype=np.uint8).reshape(-1)
    group = endpoint if group is None else np.ascontiguousarray(group, dtype=np.int64)
    k = framing_kernels()
    if any(fr.mav.signing.sign_outgoing for fr in framers):
        raw = payload.tobytes()
        pkts = [framers[e].frame(m, raw[a : a + z]) for e, m, a, z in
                zip(endpoint.tolist(), msgid.tolist(), pstart.tolist(), psize.tolist())]
        bounds = np.zeros(len(pkts) + 1, dtype=np.int64)
        np.cumsum([len(p) for p in pkts], out=bounds[1:])
        buf = b"".join(pkts)
        lo, hi, ep = k.datagrams(bounds, group, max_datagram)
        return buf, bounds.tolist(), [[a, b, e] for a, b, e in zip(lo.tolist(), hi.tolist(), ep.tolist())]
    mavs = [fr.mav for fr in framers]
    senders = np.array([(m.seq, m.srcSystem, m.srcComponent) for m in mavs], dtype=np.int64).reshape(-1, 3)
    out, bounds, dgrams = k.frame_datagrams(payload, pstart, psize, msgid, crc_extra_table(), endpoint, group, senders,
                                            max_datagram)
    for m, q in zip(mavs, senders[:, 0].tolist()):
        m.seq = q
    return out.tobytes(), bounds.tolist(), dgrams.tolist()




def detection_records(tick: int, det: DetWire) -> tuple[np.ndarray, np.ndarray]:
    """Every CUAS_DETECTIONS payload of one tick as ``DET_DTYPE`` records, endpoint by endpoint
    (each endpoint's parts in order), and the number of parts of each endpoint."""
    b = np.asarray(det.bounds, dtype=np.int64)
    parts = (np.diff(b) + DET_PER_MSG - 1) // DET_PER_MSG
    first = np.cumsum(parts) - parts
    total = int(parts.sum())
    rec = np.zeros(total, dtype=DET_DTYPE)
    if total == 0:
        return rec, parts
    rec["tick"] = tick
    rec["res_mm"] = det.res_mm
    k = framing_kernels()
    k.detection_heads(rec["part"], rec["parts"], rec["count"], b, DET_PER_MSG)
    k.pack_detections(
        rec["dx"], rec["dy"], rec["info"], np.asarray(det.endpoint, dtype=np.int64), b, first,
        np.asarray(det.offsets, dtype=np.int16), np.asarray(det.info, dtype=np.uint8), DET_PER_MSG)
    return rec, parts


def detections_from_payloads(payloads: list[bytes], counts_per_endpoint_parts: list[int]) -> tuple:
    """Inverse of ``detection_records`` for one tick: payloads in endpoint order, then the number
    of parts of each endpoint; returns (res_mm, offsets (K, 2) int16, info (K,), rows per endpoint)."""
    if not payloads:
        return 100, np.zeros((0, 2), dtype=np.int16), np.zeros(0, dtype=np.uint8), np.zeros(len(counts_per_endpoint_parts), dtype=np.int64)
    rec = np.frombuffer(b"".join(payloads), dtype=DET_DTYPE)
    offsets, info, rows = framing_kernels().unpack_detections(
        rec["count"], rec["dx"], rec["dy"], rec["info"], np.asarray(counts_per_endpoint_parts, dtype=np.int64),
        DET_PER_MSG)
    return int(rec["res_mm"][0]), offsets, info, rows


def scenario_announcement(text: str, *, name: str, seed: int, session: int, trial: int, speedup: float,
                          n_allies: int, n_sensors: int) -> list[tuple]:
    """The CUAS_SCENARIO messages that announce a trial, as ``(msgid, field values)`` for
    ``Framer.encode``: the scenario ``text`` (ASCII JSON) in parts, each with the trial's header."""
    raw = text.encode("ascii")
    chunks = [raw[i : i + SCENARIO_TEXT_PER_MSG] for i in range(0, len(raw), SCENARIO_TEXT_PER_MSG)] or [b""]
    if len(chunks) > 255:
        raise ValueError(f"a scenario of {len(raw)} bytes does not fit 255 CUAS_SCENARIO parts")
    digest = zlib.crc32(raw)
    head = (int(seed) & 0xFFFFFFFFFFFFFFFF, session, trial, digest, float(speedup), n_allies, n_sensors)
    return [(ID_SCENARIO, (*head, k, len(chunks), name.encode()[:32], c)) for k, c in enumerate(chunks)]
