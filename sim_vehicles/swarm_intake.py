"""The swarm's intake: datagrams read at the vehicle and clock endpoints, routed and handled.

In lockstep the vehicle sockets sit in an epoll of their own that wakes the loop once when a
tick's commands start to arrive (``_burst``). A burst of ``BULK_MIN`` datagrams or more goes
through ``_intake`` (every packet found and checked in one compiled call, the per-tick commands
applied in bulk), a smaller one datagram by datagram (``_datagram``); both leave the same state
(``tests/sim_vehicles/test_swarm_intake.py``). ``SwarmIntake`` is a part of
``sim_vehicles.swarm.Swarm`` (its state is the swarm's).
"""

from __future__ import annotations

import select
import time

import numpy as np

from sim_vehicles.intake import CommandRows, CommandRule, CommandTargets, apply_commands
from sim_vehicles.protocol import codec
from sim_vehicles.swarm_clock import clock_request
from sim_vehicles.swarm_endpoints import Endpoint
from sim_vehicles.vehicles import HEARTBEAT

BURST_POLL_S = 0.0003  # lockstep: while commands arrive, how often the vehicle sockets are read
BULK_MIN = 16  # datagrams in a burst from which the bulk intake costs less (machine A: ~16)

_NO_FLAGS, _NO_BOOL, _NO_U8 = np.zeros(0, dtype=np.int64), np.zeros(0, dtype=bool), np.zeros(0, dtype=np.uint8)


_OWN: tuple | None = None
_TARGET_AT = {84: 13, 54003: 2, 54004: 2, 54005: 4}  # target_system in the hot messages' wire tuples


def _own_commands(fr: codec.Framer) -> tuple:
    """The per-tick commands applied in bulk: their ids, the endpoint kind they go to (0 ally,
    1 radar) and where their ``target_system`` byte sits in the payload."""
    global _OWN
    if _OWN is None:
        ids = (84, 54003, 54004)
        _OWN = (
            np.array(ids, dtype=np.int64),
            np.array([0, 0, 1], dtype=np.int64),
            np.array([fr.spec(m).dtype.fields["target_system"][1] for m in ids], dtype=np.int64),
        )
    return _OWN


class SwarmIntake:
    """The incoming side of the swarm: its endpoints' datagrams read, routed to their system and handled."""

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
        burst = codec.scan_burst([g[1] for g in got], [g[0].fr for g in got])
        blob, buf, start, plen, msgid, sysid, compid, signed, dgram, bad, ok = burst
        k = codec.framing_kernels()
        for d in np.flatnonzero(bad).tolist():
            addr = got[d][2]
            self.counters.bump("malformed or unsigned packet", f"from {addr[0]}:{addr[1]}")
        w = self.world
        # the per-tick commands to the endpoint's own vehicle: SET_POSITION_TARGET_LOCAL_NED and
        # CUAS_ALLY_COMMAND at an ally, CUAS_SENSOR_COMMAND at a radar (target 0 or that system)
        kind_d = np.array(
            [
                0
                if (g[0].kind == "ally" and g[0].index < w.n_allies)
                else (1 if (g[0].kind == "sensor" and g[0].index < w.n_gr) else 2)
                for g in got
            ],
            dtype=np.int64,
        )
        sys_d = np.array([g[0].sysid for g in got], dtype=np.int64)
        ep_ix = np.array([g[0].index for g in got], dtype=np.int64)[dgram]
        ids, kinds, target_at = _own_commands(self.clock.fr)
        hot = k.own_commands(burst, kind_d, sys_d, codec.OwnCommands(ids, kinds, target_at))
        # 0: one at a time; 1, 2, 3: 84, 54003, 54004 in bulk
        rows = {}
        for code, mid in enumerate(ids.tolist(), 1):
            sel = np.flatnonzero(hot == code)
            if sel.size:
                spec = self.clock.fr.spec(mid)
                rows[code] = (
                    sel,
                    k.gather_payloads(buf, start[sel], plen[sel], spec.size).reshape(-1).view(spec.dtype),
                )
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
                self.fleet.setpoints(
                    i,
                    rec["time_boot_ms"].astype(np.int64),
                    rec["coordinate_frame"].astype(np.int64),
                    rec["type_mask"].astype(np.int64),
                    rec["vx"].astype(np.float64),
                    rec["vy"].astype(np.float64),
                    rec["yaw_rate"].astype(np.float64),
                )
            elif code == 2:
                self.fleet.ally_commands(
                    i, rec["tick"].astype(np.int64), rec["eo_rate"].astype(np.float64), rec["flags"].astype(np.int64)
                )
            else:  # the radars' rates, clipped to [-1, 1]
                out = apply_commands(
                    CommandRows(i, rec["tick"].astype(np.int64), rec["rate"].astype(np.float64), _NO_FLAGS),
                    CommandTargets(self.gr_cmd_tick, self.gr_rate, _NO_BOOL, _NO_U8),
                    CommandRule(0, 0, -1.0, 1.0),
                )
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
            self._handle_clock(clock_request(ep.fr, m), addr)
        elif msgid == 76:
            d = self.d
            self.send(
                self.clock,
                [
                    d.MAVLink_command_ack_message(
                        m.command, d.MAV_RESULT_UNSUPPORTED, 0, 0, m.get_srcSystem(), m.get_srcComponent()
                    )
                ],
                to=addr,
            )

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
            self.send(
                ep,
                [d.MAVLink_command_ack_message(m.command, res, 0, 0, m.get_srcSystem(), m.get_srcComponent())] + extra,
                to=addr,
            )
        elif mid == 21:  # no parameters on a radar
            pass
