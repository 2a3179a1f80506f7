"""The SITL swarm (``cuas swarm``): one world, one MAVLink 2 endpoint per vehicle over UDP.

Endpoints, each its own socket on loopback (docs/design.md, section 3):

- ally ``i``: sysid ``i + 1``, component 1, an ArduCopter-like autopilot (``vehicles``);
- ground radar ``g``: sysid ``201 + g``, component 158 (peripheral), ``MAV_AUTOPILOT_INVALID``;
- the simulation clock: sysid 250, component 250: lockstep steps, resets, trial status.

Every endpoint sends to the GCS address (``--gcs``, default 127.0.0.1:14550) and answers whoever
talks to it. The enemies are on the red link (``redlink``), inside this process. HEARTBEAT,
SYS_STATUS, GLOBAL_POSITION_INT flow at wall-time rates.

This module is the swarm's loop: its endpoints, what it sends, the wall-time streams and
``Swarm.run``. The parts: ``swarm_endpoints`` (a socket and its codec state), ``swarm_intake``
(datagrams read, routed, handled) and ``swarm_clock`` (lockstep steps, resets, the tick's batch,
the announcement of what the swarm runs).
"""

from __future__ import annotations

import secrets
import select
import selectors
import sys
import time
from dataclasses import dataclass

import numpy as np

from sim_vehicles.detlog import DetectionLogWriter
from sim_vehicles.protocol import codec
from sim_vehicles.protocol.busypoll import DEFAULT_BUDGET_S, BusyPoll
from sim_vehicles.protocol.tlog import TlogWriter
from sim_vehicles.redlink import RedLink
from sim_vehicles.scenario import Scenario, load_scenario
from sim_vehicles.swarm_clock import SwarmClock, trial_seed
from sim_vehicles.swarm_endpoints import MAX_DATAGRAM, Endpoint
from sim_vehicles.swarm_intake import SwarmIntake
from sim_vehicles.vehicles import GLOBAL_POSITION_INT, HEARTBEAT, SYS_STATUS, AllyAutopilots, Counters
from sim_vehicles.world import World

POLL_S = 0.05  # lockstep: how often the vehicle sockets are read between step requests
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


class Swarm(SwarmIntake, SwarmClock):
    """The swarm process: the world, its endpoints, the clock and the red link."""

    def __init__(self, cfg: SwarmConfig) -> None:
        self.cfg = cfg
        self.d = codec.dialect()
        self.scenario: Scenario = load_scenario(cfg.scenario)
        self.session = secrets.randbits(32) or 1  # this process on the link (CUAS_TRIAL_STATUS.session)
        self.trial = 0  # one more at every new trial (CUAS_TRIAL_STATUS.trial)
        self._text: tuple[Scenario, str] | None = None  # the scenario and its announced text
        self.world = World(self.scenario, seed=trial_seed(cfg.seed))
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
            self.sensors.append(
                self._endpoint("sensor", g, codec.SENSOR_SYSID_BASE + 1 + g, codec.PERIPHERAL_COMPID, 200 + g)
            )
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
        pkts = [
            (fr.frame(m[0], m[1]) if type(m[1]) is bytes else fr.encode(m[0], *m[1]))
            if type(m) is tuple
            else fr.pack(m)
            for m in msgs
        ]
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

    # -- wall-time streams ------------------------------------------------------------------

    def _sensor_heartbeat(self):
        d = self.d
        return d.MAVLink_heartbeat_message(
            d.MAV_TYPE_ONBOARD_CONTROLLER, d.MAV_AUTOPILOT_INVALID, 0, 0, d.MAV_STATE_ACTIVE, 3
        )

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


def _open_detlog(path: str):
    """The detection log (docs/design.md, section 5) with its ally-telemetry and truth siblings."""

    return DetectionLogWriter(path)


def log(msg: str) -> None:
    print(f"cuas swarm: {msg}", file=sys.stderr, flush=True)
