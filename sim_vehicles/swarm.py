"""The SITL swarm (``cuas swarm``): one world, one MAVLink 2 endpoint per vehicle over UDP.

Endpoints, each its own socket on loopback (docs/design.md, section 3):

- ally ``i``: sysid ``i + 1``, component 1, an ArduCopter-like autopilot (``vehicles``);
- ground radar ``g``: sysid ``201 + g``, component 158 (peripheral), ``MAV_AUTOPILOT_INVALID``;
- the simulation clock: sysid 250, component 250: lockstep steps, resets, trial status.

Every endpoint sends to the GCS address (``--gcs``, default 127.0.0.1:14550) and answers whoever
talks to it. The enemies are on the red link (``redlink``), inside this process.

Clock. In lockstep the world advances one tick per CUAS_CLOCK step request whose commands have
all arrived (else the reply says INCOMPLETE and the GCS resends); a repeated request id gets the
same batch again, so a lost datagram costs a retry, never a divergence. In real time the world
ticks every ``dt / speedup`` of wall time with whatever setpoints the vehicles hold. Each tick's
batch is: per ground radar CUAS_SENSOR_STATE + CUAS_DETECTIONS, per ally LOCAL_POSITION_NED +
ATTITUDE + CUAS_ALLY_STATE + CUAS_DETECTIONS, then the clock's CUAS_TRIAL_STATUS (which counts
the batch's messages). HEARTBEAT, SYS_STATUS, GLOBAL_POSITION_INT flow at wall-time rates.

Announcement. The clock tells what it runs, so that a ground station learns its fleet from the
link: CUAS_SCENARIO (the scenario as JSON in parts, the trial's seed, its allies and sensors,
the clock's speed) goes out before the first batch of every trial and once a second. Every
CUAS_TRIAL_STATUS names the swarm (``session``, drawn at start) and the trial (``trial``, one
more at every reset), so that a station tells another trial or another swarm from this one.
"""

from __future__ import annotations

import secrets
import select
import selectors
import socket
import sys
import time
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from sim_vehicles.protocol import codec
from sim_vehicles.protocol.tlog import TlogWriter
from sim_vehicles.protocol.busypoll import DEFAULT_BUDGET_S, BusyPoll
from sim_vehicles.redlink import RedLink
from sim_vehicles.scenario import Scenario, load_scenario, scenario_text
from sim_vehicles.vehicles import (
    GLOBAL_POSITION_INT, HEARTBEAT, SYS_STATUS, AllyAutopilots, Counters, kernels, wire_args,
)
from sim_vehicles.world import World
from sim_vehicles.detlog import DetectionLogWriter

MAX_DATAGRAM = 1400
RAW_IDS = (84, 54003, 54004, 54005)  # the per-tick commands: parsed to wire tuples, no message objects
STATE_OK, STATE_INCOMPLETE, STATE_STALE, STATE_ERROR, STATE_REALTIME = 0, 1, 2, 3, 4
OP_STEP, OP_RESET, OP_QUERY = 0, 1, 2
POLL_S = 0.05  # lockstep: how often the vehicle sockets are read between step requests
BURST_POLL_S = 0.0003  # lockstep: while commands arrive, how often the vehicle sockets are read
BULK_MIN = 16  # datagrams in a burst from which the bulk intake costs less (machine A: ~16)
STREAM_ROUND_S = 0.25  # wall-time streams go out in rounds
DEFAULT_STREAMS_S = {HEARTBEAT: 1.0, SYS_STATUS: 1.0, GLOBAL_POSITION_INT: 0.25}


@dataclass(frozen=True, kw_only=True)
class SwarmConfig:
    """How ``cuas swarm`` runs."""

    scenario: str = "default"
    seed: int | None = None
    gcs: tuple[str, int] = ("127.0.0.1", 14550)
    """Where every endpoint sends (the GCS listens there)."""
    host: str = "127.0.0.1"
    """Address the endpoints bind to (loopback only by default)."""
    port_base: int = 0
    """0: ephemeral ports; else ally i binds port_base + i, radar g port_base + 200 + g, clock port_base + 250."""
    red_port: int = 0
    """Port of the red link's attacker endpoint (0: ephemeral)."""
    lockstep: bool = True
    speedup: float = 1.0
    signing_key: bytes | None = None
    tlog: str | None = None
    detections_log: str | None = None
    quiet: bool = False
    busy_poll_s: float = DEFAULT_BUDGET_S
    """Lockstep: spin up to this long before sleeping on the next request (``busypoll``; 0: off)."""


class Clock(NamedTuple):
    """CUAS_CLOCK, the GCS's request to the simulation clock."""

    seed: int
    request_id: int
    tick: int
    n_commands: int
    target_system: int
    target_component: int
    op: int
    has_seed: int
    scenario: bytes


_CLOCK_IX: tuple | None = None
_NO_FLAGS, _NO_BOOL, _NO_U8 = np.zeros(0, dtype=np.int64), np.zeros(0, dtype=bool), np.zeros(0, dtype=np.uint8)


_OWN: tuple | None = None
_TARGET_AT = {84: 13, 54003: 2, 54004: 2, 54005: 4}  # target_system in the hot messages' wire tuples


def _own_commands(fr: codec.Framer) -> tuple:
    """The per-tick commands applied in bulk: their ids, the endpoint kind they go to (0 ally,
    1 radar) and where their ``target_system`` byte sits in the payload."""
    global _OWN
    if _OWN is None:
        ids = (84, 54003, 54004)
        _OWN = (np.array(ids, dtype=np.int64), np.array([0, 0, 1], dtype=np.int64),
                np.array([fr.spec(m).dtype.fields["target_system"][1] for m in ids], dtype=np.int64))
    return _OWN


def _clock(fr: codec.Framer, t: tuple) -> Clock:
    global _CLOCK_IX
    if _CLOCK_IX is None:
        _CLOCK_IX = tuple(fr.spec(54005).index(n) for n in Clock._fields)
    return Clock(*[t[k] for k in _CLOCK_IX])


class Endpoint:
    """One MAVLink endpoint: its socket, its pymavlink state, who it talks to."""

    __slots__ = ("sock", "mav", "fr", "sysid", "compid", "peers", "kind", "index")

    def __init__(self, host: str, port: int, sysid: int, compid: int, key: bytes | None, kind: str, index: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.sock.bind((host, port))
        self.sock.setblocking(False)
        self.mav = codec.make_mav(sysid, compid, key)
        self.fr = codec.Framer(self.mav, raw_ids=RAW_IDS)
        self.sysid = sysid
        self.compid = compid
        self.peers: dict[tuple, float] = {}
        self.kind = kind
        self.index = index


class Swarm:
    """The swarm process: the world, its endpoints, the clock and the red link."""

    def __init__(self, cfg: SwarmConfig) -> None:
        self.cfg = cfg
        self.d = codec.dialect()
        self.scenario: Scenario = load_scenario(cfg.scenario)
        self.session = secrets.randbits(32) or 1  # this process on the link (CUAS_TRIAL_STATUS.session)
        self.trial = 0  # one more at every new trial (CUAS_TRIAL_STATUS.trial)
        self._text: tuple[Scenario, str] | None = None  # the scenario and its announced text
        self.world = World(self.scenario, seed=_seed(cfg.seed))
        self.counters = Counters()
        self.fleet = AllyAutopilots(self.d, self.world, self.counters, lockstep=cfg.lockstep)
        self.red = RedLink(cfg.host, cfg.red_port)
        self.sel = selectors.DefaultSelector()
        # lockstep: the vehicle sockets in an epoll of their own, which wakes the loop once when
        # a tick's commands start to arrive, and says which sockets have something to read
        self._vpoll = select.epoll() if cfg.lockstep else None
        self._vfd: dict[int, Endpoint] = {}
        if self._vpoll is not None:
            self.sel.register(self._vpoll, selectors.EVENT_READ, None)
        self._busy = BusyPoll(cfg.busy_poll_s if cfg.lockstep else 0.0)
        self._busy_burst = BusyPoll(cfg.busy_poll_s if cfg.lockstep else 0.0)
        self.allies: list[Endpoint] = []
        self.sensors: list[Endpoint] = []
        self.clock = self._endpoint("clock", 0, codec.CLOCK_SYSID, codec.CLOCK_COMPID, 250)
        if self._vpoll is not None:  # marks a step request that came during a burst (``_burst``)
            self._vpoll.register(self.clock.sock.fileno(), select.EPOLLIN)
        self.tlog = TlogWriter(cfg.tlog) if cfg.tlog else None
        self.detlog = None
        if cfg.detections_log:
            self.detlog = _open_detlog(cfg.detections_log)
        self.gcs_addr = cfg.gcs
        self.last_request = 0
        self.last_batch: tuple | None = None
        self.stream_due: dict[tuple[str, int, int], float] = {}
        self.messages_sent = 0
        self.bytes_sent = 0
        self.ticks = 0
        self.running = True
        self._next_poll = 0.0
        self.requester = None
        self._new_trial()
        # the first trial's batch, then its announcement: a GCS that hears the clock first has the
        # whole batch in its socket already, and drops it at its reset
        self._send_batch(0.0, np.zeros(self.world.n_allies), 0)
        self._announce()

    # -- endpoints ------------------------------------------------------------------------

    def _endpoint(self, kind: str, index: int, sysid: int, compid: int, offset: int) -> Endpoint:
        port = self.cfg.port_base + offset if self.cfg.port_base else 0
        ep = Endpoint(self.cfg.host, port, sysid, compid, self.cfg.signing_key, kind, index)
        # lockstep: the clock wakes the loop, and the vehicles' epoll once when a tick's commands
        # start to arrive (``_burst``); they are read at each step request and every POLL_S too
        if kind == "clock" or not self.cfg.lockstep:
            self.sel.register(ep.sock, selectors.EVENT_READ, ep)
        else:
            self._vpoll.register(ep.sock.fileno(), select.EPOLLIN)
            self._vfd[ep.sock.fileno()] = ep
        return ep

    def _new_trial(self) -> None:
        w = self.world
        while len(self.allies) < w.n_allies:
            i = len(self.allies)
            if i + 1 > codec.MAX_ALLIES:
                raise ValueError(f"at most {codec.MAX_ALLIES} allies fit the sysid plan")
            self.allies.append(self._endpoint("ally", i, i + 1, codec.AUTOPILOT_COMPID, i))
        while len(self.sensors) < w.n_gr:
            g = len(self.sensors)
            self.sensors.append(self._endpoint("sensor", g, codec.SENSOR_SYSID_BASE + 1 + g, codec.PERIPHERAL_COMPID, 200 + g))
        self.trial += 1
        self.fleet.reset(w)
        self.red.reset(w.n_enemies)
        self.gr_rate = np.ones(w.n_gr)
        self.gr_cmd_tick = np.full(w.n_gr, -1, dtype=np.int64)
        self.res_mm = codec.det_resolution_mm(float(w.sensors.range_m.max()))
        self.dt_s = w.params.dt_s

    def addresses(self) -> dict:
        """The ports the endpoints are bound to (printed at start)."""
        return {
            "clock": self.clock.sock.getsockname()[1],
            "allies": [ep.sock.getsockname()[1] for ep in self.allies[: self.world.n_allies]],
            "sensors": [ep.sock.getsockname()[1] for ep in self.sensors[: self.world.n_gr]],
            "red_attacker": self.red.attacker_addr[1],
        }

    def send(self, ep: Endpoint, msgs: list, to: tuple | None = None) -> None:
        """Frame ``msgs`` from ``ep`` into datagrams and send them to the GCS (and its peers)."""
        if not msgs:
            return
        fr = ep.fr
        pkts = [(fr.frame(m[0], m[1]) if type(m[1]) is bytes else fr.encode(m[0], *m[1])) if type(m) is tuple else fr.pack(m)
                for m in msgs]
        dests = [to] if to is not None else self._dests(ep)
        buf = b""
        out = []
        for p in pkts:
            if buf and len(buf) + len(p) > MAX_DATAGRAM:
                out.append(buf)
                buf = b""
            buf += p
        out.append(buf)
        sendto = ep.sock.sendto
        for dest in dests:
            for dg in out:
                try:
                    sendto(dg, dest)
                except OSError:
                    self.counters.bump("send error", str(dest))
        self.messages_sent += len(pkts) * len(dests)
        self.bytes_sent += sum(map(len, out)) * len(dests)
        if self.tlog is not None:
            for p in pkts:
                self.tlog.write(p)

    def _dests(self, ep: Endpoint, now: float | None = None) -> list:
        if not ep.peers:
            return [self.gcs_addr]
        if now is None:
            now = time.monotonic()
        if len(ep.peers) == 1 and now - ep.peers.get(self.gcs_addr, -np.inf) <= 10.0:
            return [self.gcs_addr]  # the common case: the GCS is the only (live) peer
        dests = [self.gcs_addr]
        for addr, seen in list(ep.peers.items()):
            if now - seen > 10.0:
                del ep.peers[addr]
            elif addr != self.gcs_addr:
                dests.append(addr)
        return dests

    # -- incoming -------------------------------------------------------------------------

    def _drain_all(self, eps: list) -> None:
        """Read every datagram waiting at the endpoints ``eps`` and handle them (``_handle_got``)."""
        got = []
        for ep in eps:
            recv = ep.sock.recvfrom
            while True:
                try:
                    data, addr = recv(65536)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:
                    break
                got.append((ep, data, addr))
        self._handle_got(got)

    def _recv_ready(self, events=None) -> list:
        """Lockstep: one datagram from each vehicle socket that has one (the epoll's ``events``,
        polled now if not given, say which)."""
        got = []
        vfd = self._vfd
        for fd, _ in self._vpoll.poll(0) if events is None else events:
            ep = vfd.get(fd)
            if ep is None:  # the clock's socket: it marks the step request (``_burst``)
                continue
            try:
                data, addr = ep.sock.recvfrom(65536)
            except OSError:  # BlockingIOError included: read meanwhile
                continue
            got.append((ep, data, addr))
        return got

    def _drain_vehicles(self) -> None:
        """Lockstep: read and handle every datagram waiting at the vehicle sockets."""
        got = []
        while True:
            new = self._recv_ready()
            if not new:
                break
            got += new
        self._handle_got(got)

    def _burst(self) -> bool:
        """Lockstep: a tick's commands are arriving (the vehicles' epoll woke the loop). Read them
        as they come, every ``BURST_POLL_S``, and handle every ``BULK_MIN`` at once while the GCS
        is still sending, until the clock's request is there or a round brings nothing: the step
        request then finds most of them handled. A swarm with fewer commanded vehicles than
        ``BULK_MIN`` never fills a bulk chunk: its commands are handled one by one as they come
        (each wakes the loop), instead of after the step request. The waits spin first
        (``busypoll``). Returns whether the clock's request is waiting."""
        got = []
        clock, clock_fd = [self.clock.sock], self.clock.sock.fileno()
        w = self.world
        small = w.n_allies + w.n_gr < BULK_MIN
        # the clock's socket is in the vehicles' epoll too: one poll says what came. A small
        # swarm waits on that poll, so each command wakes it as well as the step request; a large
        # one sleeps on the clock's socket alone between its rounds
        vpoll = self._vpoll.poll
        events = vpoll(0)
        while True:
            at_clock = any(fd == clock_fd for fd, _ in events)
            new = self._recv_ready(events)
            got += new
            if small or len(got) >= BULK_MIN:
                self._handle_got(got)
                got = []
            if at_clock or not new:
                break
            if small:
                events = self._busy_burst.wait(vpoll, BURST_POLL_S)
            elif select.select(clock, [], [], BURST_POLL_S)[0]:
                at_clock = True
                break
            else:
                events = vpoll(0)
        self._handle_got(got)
        return at_clock

    def _handle_got(self, got: list) -> None:
        """Received datagrams ``(endpoint, data, addr)``, in arrival order. A burst of ``BULK_MIN``
        or more (a lockstep tick of a large swarm) goes through ``_intake``: all their packets
        found and checked in one compiled call, the per-tick commands to their own vehicle
        applied in bulk; a smaller one datagram by datagram (``_datagram``), which costs less
        below that size. Both leave the same state (``tests/sim_vehicles/test_swarm_intake.py``)."""
        if len(got) >= BULK_MIN:
            self._intake(got)
        else:
            for ep, data, addr in got:
                self._datagram(ep, data, addr)

    def _record_in(self, data: bytes) -> None:
        """A received datagram's packets into the tlog (when one is written)."""
        if self.tlog is not None:
            self.tlog.write(data)

    def _datagram(self, ep: Endpoint, data: bytes, addr) -> None:
        if self.tlog is not None:
            self._record_in(data)
        items, bad = ep.fr.parse(data)
        if bad:
            self.counters.bump("malformed or unsigned packet", f"from {addr[0]}:{addr[1]}")
        if not items:
            return
        ep.peers[addr] = time.monotonic()
        for item in items:
            self._handle(ep, item, addr)

    def _intake(self, got: list) -> None:
        if self.tlog is not None:
            for _, data, _ in got:
                self._record_in(data)
        blob, buf, start, plen, msgid, sysid, compid, signed, dgram, bad, ok = codec.scan_burst([g[1] for g in got], [g[0].fr for g in got])
        k = codec.framing_kernels()
        for d in np.flatnonzero(bad).tolist():
            addr = got[d][2]
            self.counters.bump("malformed or unsigned packet", f"from {addr[0]}:{addr[1]}")
        w = self.world
        # the per-tick commands to the endpoint's own vehicle: SET_POSITION_TARGET_LOCAL_NED and
        # CUAS_ALLY_COMMAND at an ally, CUAS_SENSOR_COMMAND at a radar (target 0 or that system)
        kind_d = np.array([0 if (g[0].kind == "ally" and g[0].index < w.n_allies) else
                           (1 if (g[0].kind == "sensor" and g[0].index < w.n_gr) else 2) for g in got], dtype=np.int64)
        sys_d = np.array([g[0].sysid for g in got], dtype=np.int64)
        ep_ix = np.array([g[0].index for g in got], dtype=np.int64)[dgram]
        ids, kinds, target_at = _own_commands(self.clock.fr)
        hot = k.own_commands(buf, start, plen, msgid, ok, dgram, kind_d, sys_d, ids, kinds, target_at)
        # 0: one at a time; 1, 2, 3: 84, 54003, 54004 in bulk
        rows = {}
        for code, mid in enumerate(ids.tolist(), 1):
            sel = np.flatnonzero(hot == code)
            if sel.size:
                spec = self.clock.fr.spec(mid)
                rows[code] = (sel, k.gather_payloads(buf, start[sel], plen[sel], spec.size).reshape(-1).view(spec.dtype))
        # a datagram with a message makes its sender a peer of the endpoint (before its messages)
        slow = np.flatnonzero(ok & (hot == 0))
        if not slow.size:  # the common burst: every packet a per-tick command
            now = time.monotonic()
            for d in np.unique(dgram[ok]).tolist():
                ep, _, addr = got[d]
                ep.peers[addr] = now
            self._apply(rows, ep_ix, None)
            return
        # otherwise one packet at a time in arrival order, runs of per-tick commands in bulk
        pos = 0
        peer_d = -1
        for j in np.flatnonzero(ok).tolist():
            d = int(dgram[j])
            ep, _, addr = got[d]
            if hot[j]:
                if d != peer_d:
                    ep.peers[addr] = time.monotonic()
                    peer_d = d
                continue
            mid, p = int(msgid[j]), int(plen[j])
            value = ep.fr.value_at(blob, int(start[j]), mid, p, 12 + p + (13 if signed[j] else 0))
            if value is None:  # a packet pymavlink cannot make sense of: counted, never a crash
                self.counters.bump("malformed or unsigned packet", f"from {addr[0]}:{addr[1]}")
                continue
            if j > pos:
                self._apply(rows, ep_ix, (pos, j))
            pos = j + 1
            if d != peer_d:
                ep.peers[addr] = time.monotonic()
                peer_d = d
            self._handle(ep, (mid, int(sysid[j]), int(compid[j]), value), addr)
        if start.shape[0] > pos:
            self._apply(rows, ep_ix, (pos, start.shape[0]))

    def _apply(self, rows: dict, ep_ix: np.ndarray, span: tuple | None) -> None:
        """The bulk per-tick commands (packets ``span[0]:span[1]``, or all) in arrival order."""
        for code in (1, 2, 3):
            got = rows.get(code)
            if got is None:
                continue
            sel, rec = got
            if span is not None:
                keep = (sel >= span[0]) & (sel < span[1])
                if not keep.any():
                    continue
                sel, rec = sel[keep], rec[keep]
            i = ep_ix[sel]
            if code == 1:
                self.fleet.setpoints(i, rec["time_boot_ms"].astype(np.int64), rec["coordinate_frame"].astype(np.int64),
                                     rec["type_mask"].astype(np.int64), rec["vx"].astype(np.float64),
                                     rec["vy"].astype(np.float64), rec["yaw_rate"].astype(np.float64))
            elif code == 2:
                self.fleet.ally_commands(i, rec["tick"].astype(np.int64), rec["eo_rate"].astype(np.float64),
                                         rec["flags"].astype(np.int64))
            else:  # the radars' rates, clipped to [-1, 1]
                out = kernels().apply_commands(i, rec["tick"].astype(np.int64), rec["rate"].astype(np.float64), _NO_FLAGS,
                                     self.gr_cmd_tick, self.gr_rate, _NO_BOOL, _NO_U8, 0, 0, -1.0, 1.0)
                for q in np.flatnonzero(out).tolist():
                    self.counters.bump("NaN command", f"sensor {codec.SENSOR_SYSID_BASE + 1 + i[q]}")

    def _route(self, ep: Endpoint, item, addr) -> Endpoint | None:
        """MAVLink routing: a message for another of our systems that reached this endpoint is
        handed to that system's endpoint, unless its sender also talks to that endpoint directly
        (clients such as MAVSDK send to every peer; mavutil's udpin only to the last one)."""
        msgid, _, _, m = item
        if type(m) is tuple:
            pos = _TARGET_AT.get(msgid)
            target = m[pos] if pos is not None else None
        else:
            target = getattr(m, "target_system", None)
        if not target or target == ep.sysid:
            return ep
        w = self.world
        if 1 <= target <= w.n_allies:
            dest = self.allies[target - 1]
        elif codec.SENSOR_SYSID_BASE < target <= codec.SENSOR_SYSID_BASE + w.n_gr:
            dest = self.sensors[target - codec.SENSOR_SYSID_BASE - 1]
        elif target == codec.CLOCK_SYSID:
            dest = self.clock
        else:
            return ep  # the vehicle counts it: a command for a drone that does not exist
        if addr in dest.peers:
            return None  # it got its own copy
        return dest

    def _handle(self, ep: Endpoint, item, addr) -> None:
        msgid, _, _, m = item
        routed = self._route(ep, item, addr)
        if routed is None:
            return
        ep = routed
        if ep.kind == "ally":
            if ep.index >= self.world.n_allies:
                self.counters.bump("message for a drone that does not exist", f"sysid {ep.sysid}")
                return
            if type(m) is tuple:
                self.fleet.raw(ep.index, msgid, m)
                return
            replies = self.fleet.handle(ep.index, m, time.monotonic())
            if replies:
                self.send(ep, replies, to=addr if addr != self.gcs_addr else None)
        elif ep.kind == "sensor":
            self._handle_sensor(ep, msgid, m, addr)
        elif msgid == 54005:
            self._handle_clock(_clock(ep.fr, m), addr)
        elif msgid == 76:
            d = self.d
            self.send(self.clock, [d.MAVLink_command_ack_message(m.command, d.MAV_RESULT_UNSUPPORTED, 0, 0, m.get_srcSystem(), m.get_srcComponent())], to=addr)

    def _handle_sensor(self, ep: Endpoint, mid: int, m, addr) -> None:
        d = self.d
        g = ep.index
        if g >= self.world.n_gr:
            self.counters.bump("message for a sensor that does not exist", f"sysid {ep.sysid}")
            return
        if type(m) is tuple:  # CUAS_SENSOR_COMMAND: tick, rate, target_system, target_component
            if mid != 54004:
                self.counters.bump("message a sensor does not take", f"msgid {mid} at sensor {ep.sysid}")
                return
            tick, rate, target = m[0], m[1], m[2]
        else:
            target = getattr(m, "target_system", None)
        if target is not None and target not in (0, ep.sysid):
            self.fleet._elsewhere(target, ep.sysid)
            return
        if mid == 54004:
            if np.isfinite(rate):
                self.gr_rate[g] = min(max(rate, -1.0), 1.0)
                self.gr_cmd_tick[g] = tick
            else:
                self.counters.bump("NaN command", f"sensor {ep.sysid}")
        elif mid == 76:
            res = d.MAV_RESULT_UNSUPPORTED
            extra = []
            if m.command == d.MAV_CMD_REQUEST_MESSAGE and int(m.param1) == HEARTBEAT:
                res, extra = d.MAV_RESULT_ACCEPTED, [self._sensor_heartbeat()]
            self.send(ep, [d.MAVLink_command_ack_message(m.command, res, 0, 0, m.get_srcSystem(), m.get_srcComponent())] + extra, to=addr)
        elif mid == 21:  # no parameters on a radar
            pass

    def _handle_clock(self, m: "Clock", addr) -> None:
        self.requester = addr
        rid = m.request_id
        if self.last_batch is not None and rid == self.last_batch[0] and rid != 0:
            self._resend()
            return
        if rid != 0 and rid == self.last_request and m.op == OP_RESET and self.last_batch is not None:
            # real time: a repeated reset (its reply lost, or the GCS slow) after the clock ticked on:
            # the trial it started as it is now, never a second reset
            self._resend(rid)
            return
        if rid < self.last_request:
            self.counters.bump("stale clock request", f"request {rid} after {self.last_request}")
            self._status(rid, STATE_STALE, 0, addr)
            return
        if m.op == OP_RESET:
            self._reset(m, addr)
        elif m.op == OP_STEP:
            if not self.cfg.lockstep:
                self._status(rid, STATE_REALTIME, 0, addr)
                return
            self._step(m, addr)
        else:
            self._status(rid, STATE_REALTIME if not self.cfg.lockstep else STATE_OK, 0, addr)

    def _reset(self, m, addr) -> None:
        name = m.scenario.decode("utf-8", "replace") if isinstance(m.scenario, bytes) else m.scenario
        name = name.rstrip("\x00")
        if name and name != self.scenario.name and name != self.cfg.scenario:
            try:
                self.scenario = load_scenario(name)
            except Exception as exc:  # a UserError from the scenario loader: answer, never crash
                self.counters.bump("bad scenario in reset", str(exc))
                self._status(m.request_id, STATE_ERROR, 0, addr)
                return
        self.last_request = m.request_id
        self.world = World(self.scenario, seed=int(m.seed) if m.has_seed else _seed(None))
        self._new_trial()
        self._announce()
        self._send_batch(0.0, np.zeros(self.world.n_allies), m.request_id)

    def _step(self, m, addr) -> None:
        w = self.world
        k = w.tick
        if m.tick != k:
            self._status(m.request_id, STATE_STALE, 0, addr)
            return
        have = lambda: np.count_nonzero(self.fleet.commanded(k, self.dt_s)) + np.count_nonzero(self.gr_cmd_tick == k)  # noqa: E731
        if have() < m.n_commands:
            self._drain_vehicles()
            if have() < m.n_commands:
                self._status(m.request_id, STATE_INCOMPLETE, 0, addr)
                return
        self.last_request = m.request_id
        self._tick(m.request_id)

    # -- the tick -------------------------------------------------------------------------

    def _tick(self, request_id: int) -> None:
        w = self.world
        self.fleet.failsafe(time.monotonic())
        acts = self.fleet.actions(self.gr_rate)
        res = w.step(acts, self._enemy_next)
        self.ticks += 1
        self._send_batch(res.reward, res.ally_rewards, request_id)

    def _send_batch(self, reward: float, ally_rewards: np.ndarray, request_id: int) -> None:
        """The tick's batch, every endpoint's packets framed in one call (``codec.frame_batch``):
        per ground radar CUAS_SENSOR_STATE and its CUAS_DETECTIONS, per ally LOCAL_POSITION_NED,
        ATTITUDE, CUAS_ALLY_STATE and its CUAS_DETECTIONS; then the clock's CUAS_TRIAL_STATUS."""
        w = self.world
        tick, n_gr, n = w.tick, w.n_gr, w.n_allies
        payload, endpoint, msgid, pstart, psize = codec.batch_payload(
            self.clock.fr, wire_args(w), tick, self.dt_s, w.gr_heading_rad, w.detections.sensor_active[:n_gr], ally_rewards)
        plan = (self.sensors[:n_gr] + self.allies[:n], endpoint, msgid, payload, pstart, psize)
        status = (54006, (
            request_id, tick, float(reward), self.dt_s, n, n_gr,
            w.n_enemies - np.count_nonzero(w.enemies.functional), n - np.count_nonzero(w.allies.functional),
            int(endpoint.shape[0]),
            codec.OUTCOME_CODES[w.outcome], STATE_OK if self.cfg.lockstep else STATE_REALTIME, self.session, self.trial))
        self.last_batch = (request_id, plan, status)
        self._send_plan(plan)
        self._send_status(status)
        # the enemies' command for the next tick depends on this state alone (the attacker sees
        # the world, not our GCS): it crosses the red link now, while the GCS reads the batch
        self._enemy_next = self.red.command(w)
        if self.detlog is not None:
            self.detlog.write_tick(w)

    def _send_plan(self, plan: tuple) -> None:
        eps, endpoint, msgid, payload, pstart, psize = plan
        if not eps:
            return
        buf, bounds, dgrams = codec.frame_batch([ep.fr for ep in eps], endpoint, msgid, payload, pstart, psize,
                                                MAX_DATAGRAM)
        now = time.monotonic()
        dests = [self._dests(ep, now) for ep in eps]
        view = memoryview(buf)
        sent = 0
        for lo, hi, e in dgrams:
            sendto = eps[e].sock.sendto
            for dest in dests[e]:
                try:
                    sendto(view[lo:hi], dest)
                except OSError:
                    self.counters.bump("send error", str(dest))
                sent += hi - lo
        copies = [len(d) for d in dests]
        if copies.count(1) == len(copies):  # the common case: the GCS is every endpoint's one peer
            self.messages_sent += int(endpoint.shape[0])
        else:
            self.messages_sent += int(np.asarray(copies, dtype=np.int64)[endpoint].sum())
        self.bytes_sent += sent
        if self.tlog is not None:
            for k in range(len(bounds) - 1):
                self.tlog.write(buf[bounds[k] : bounds[k + 1]])

    def _send_status(self, status) -> None:
        """The status closes the batch; a lockstep reply goes to whoever asked (the GCS's clock socket)."""
        to = self.requester if status[1][0] and self.requester is not None else None
        self.send(self.clock, [status], to=to)

    def _resend(self, request_id: int | None = None) -> None:
        """The last batch again; its status answering ``request_id`` when given (a repeated real-time reset)."""
        assert self.last_batch is not None
        _, plan, status = self.last_batch
        self._send_plan(plan)
        self._send_status(status if request_id is None else (status[0], (request_id, *status[1][1:])))

    def _status(self, request_id: int, state: int, n_msgs: int, addr) -> None:
        w = self.world
        self.send(self.clock, [(54006, (
            request_id, w.tick, 0.0, self.dt_s, w.n_allies, w.n_gr, int((~w.enemies.functional).sum()),
            int((~w.allies.functional).sum()), n_msgs, codec.OUTCOME_CODES[w.outcome], state, self.session, self.trial))],
            to=addr)

    def _announce(self) -> None:
        """CUAS_SCENARIO: what this swarm runs (scenario, trial, seed, fleet), to the GCS and the
        clock's peers."""
        if self._text is None or self._text[0] is not self.scenario:
            self._text = (self.scenario, scenario_text(self.scenario))
        w = self.world
        self.send(self.clock, codec.scenario_announcement(
            self._text[1], name=self.scenario.name, seed=int(w.seed), session=self.session, trial=self.trial,
            speedup=0.0 if self.cfg.lockstep else self.cfg.speedup, n_allies=w.n_allies, n_sensors=w.n_gr))

    # -- wall-time streams ------------------------------------------------------------------

    def _sensor_heartbeat(self):
        d = self.d
        return d.MAVLink_heartbeat_message(d.MAV_TYPE_ONBOARD_CONTROLLER, d.MAV_AUTOPILOT_INVALID, 0, 0, d.MAV_STATE_ACTIVE, 3)

    def _streams(self, now: float) -> float:
        """Send what is due, in rounds (every vehicle's due streams together, one datagram each);
        returns the time of the next round."""
        w = self.world
        fastest = min([STREAM_ROUND_S] + [p for iv in self.fleet.intervals for p in iv.values()])
        nxt = now + max(fastest, 0.02)
        slack = 0.5 * STREAM_ROUND_S  # a stream due within half a round goes in this one
        gpi = None  # GLOBAL_POSITION_INT of every ally, computed once per round when one is due
        for i in range(w.n_allies):
            ep = self.allies[i]
            custom = self.fleet.intervals[i]
            due = []
            for mid in set(DEFAULT_STREAMS_S) | set(custom):
                period = custom.get(mid, DEFAULT_STREAMS_S.get(mid))
                if period is None or period == float("inf"):
                    continue
                key = ("a", i, mid)
                t = self.stream_due.get(key, 0.0)
                if now + min(slack, 0.5 * period) >= t:
                    if mid == GLOBAL_POSITION_INT:
                        gpi = gpi if gpi is not None else self.fleet.global_positions()
                        due.append((mid, gpi[i]))
                    else:
                        m = self.fleet.message(i, mid)
                        if m is not None:
                            due.append(m)
                    self.stream_due[key] = max(t + period, now + 0.5 * period)
            if due:
                self.send(ep, due)
        for ep in self.sensors[: w.n_gr] + [self.clock]:
            key = ("s", ep.sysid, 0)
            t = self.stream_due.get(key, 0.0)
            if now + slack >= t:
                self.send(ep, [self._sensor_heartbeat()])
                self.stream_due[key] = max(t + 1.0, now + 0.5)
                if ep is self.clock:
                    self._announce()
                    if not self.cfg.lockstep and not w.alive and self.last_batch is not None:
                        # real time, the trial over: its last tick again once a second, so that a GCS
                        # that lost its status (a lossy link) still learns the outcome
                        self._resend()
        self.red.heartbeats(now, w)
        return nxt

    # -- main loop --------------------------------------------------------------------------

    def run(self, duration_s: float | None = None, stop=None) -> None:
        """Serve until ``duration_s`` of wall time passed, ``stop()`` is true, or interrupted."""
        start = time.monotonic()
        period = self.dt_s / self.cfg.speedup if not self.cfg.lockstep else None
        next_tick = start + period if period else None
        next_stream = start
        while self.running:
            now = time.monotonic()
            if duration_s is not None and now - start >= duration_s:
                break
            if stop is not None and stop():
                break
            if now >= next_stream:
                next_stream = self._streams(now)
            if next_tick is not None and now >= next_tick:
                if self.world.alive:
                    self._tick(0)
                next_tick += period
                if now - next_tick > 1.0:  # far behind: do not try to catch up
                    next_tick = now + period
            wake = next_stream if next_tick is None else min(next_stream, next_tick)
            if duration_s is not None:
                wake = min(wake, start + duration_s)
            if self.cfg.lockstep:
                wake = min(wake, self._next_poll)
                if now >= self._next_poll:
                    self._next_poll = now + POLL_S
                    self._drain_vehicles()
            timeout = max(0.0, min(wake - time.monotonic(), 0.5))
            ready = [key.data for key, _ in self._busy.wait(self.sel.select, timeout)]
            if None in ready:  # the vehicles' epoll: commands are arriving
                ready.remove(None)
                if self._burst() and self.clock not in ready:  # the step request came meanwhile
                    ready.append(self.clock)
            if ready:
                self._drain_all(ready)

    def close(self) -> None:
        self.running = False
        for ep in self.allies + self.sensors + [self.clock]:
            try:
                self.sel.unregister(ep.sock)
            except (KeyError, ValueError):
                pass
            ep.sock.close()
        self.red.close()
        if self._vpoll is not None:
            try:
                self.sel.unregister(self._vpoll)
            except (KeyError, ValueError):
                pass
            self._vpoll.close()
        if self.tlog is not None:
            self.tlog.close()
        if self.detlog is not None:
            self.detlog.close()

    def stats(self) -> dict:
        c = dict(self.counters.counts)
        for ep in self.allies + self.sensors + [self.clock]:
            s = ep.mav.signing
            if s.secret_key is not None:
                c["signing_rejected"] = c.get("signing_rejected", 0) + ep.fr.rejected
                c["replays_rejected"] = c.get("replays_rejected", 0) + getattr(ep.mav, "replays", 0)
        return {"ticks": self.ticks, "messages_sent": self.messages_sent, "bytes_sent": self.bytes_sent, "ignored": c}


def _seed(seed: int | None) -> int:
    """The seed a trial runs with: the one asked for, or a fresh one (announced, so the trial can be replayed)."""
    return secrets.randbits(31) if seed is None else int(seed)


def _open_detlog(path: str):
    """The detection log (docs/design.md, section 5) with its ally-telemetry and truth siblings."""

    return DetectionLogWriter(path)


def log(msg: str) -> None:
    print(f"cuas swarm: {msg}", file=sys.stderr, flush=True)
