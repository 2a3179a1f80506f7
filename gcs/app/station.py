"""The ground station: one object that runs the live loop, tick after tick, over a ``Link``.

Each tick ``Station``:

1. takes the link's ``TickData`` (ally telemetry, sensor scans, trial status; never truth) and
   runs the estimator's ``Tracker`` on the scans;
2. drains the operator's command sources (``--console``, piped stdin, ``--script``) and applies
   them through the supervision layer (``policies.standing_orders.StandingOrders`` -> ``Supervisor``): an
   operator command outranks the expert and the AI for that drone until released, and every one
   is recorded as an intervention;
3. takes drones whose link is lost (no heartbeat for 3 s) out of the assignment; an operator's
   designation on a lost drone goes to the nearest free drone; the tactics reassign the rest;
4. asks the ``DecisionStack`` (supervision > tactics > drone layer) for this tick's setpoints and
   effector commands, adds the operator's one-shot ``fire`` orders, and hands them to the link;
5. records the tick in the trial store (samples with their source, reward advice r_H,
   interventions, demonstrations), mirrors the confirmed tracks as ADSB_VEHICLE messages,
   updates the viewer (it throttles itself to the screen rate) and the one-line live status.

Clock: the link decides. Over MAVLink the station asks the swarm for a reset and the link reads
from the reply whether the swarm runs lockstep (the station steps it as fast as it can) or in
real time (the station answers each tick the swarm produces). ``pause`` stops a lockstep clock;
a real-time swarm cannot be stopped, so there ``pause`` makes every drone hold still until
``resume``. In real time the station sends the setpoints, then does its bookkeeping, then waits
(it wraps the link's ``wait_tick`` for the duration of one ``step``); a silent swarm never ends
the session: the links are watched meanwhile.

Fleet and scenario: the link's. What the swarm announced (``MavlinkLink.swarm``) replaces the
station's scenario at every trial, so the parameters, the drones and the records are the swarm's.
When the link carries another trial than the one in play (``TrialChanged``: the swarm was
restarted, or someone else reset it), the trial in play ends as ``interrupted``, recorded, and
the next one takes over the new trial (real time) or resets it (lockstep), with a fresh picture:
tracker, decision stack, operator orders, script, ``--max-ticks``.

The blue link's tlog: the station taps its own link sockets (``TlogTap``) and writes every
packet it receives and sends, one file per recorded trial, in the ``.tlog`` format of the
MAVLink tools (big-endian uint64 microseconds before each packet). The tap also timestamps the
arrival of each tick's last datagram and the sending of its last setpoint: the loop latency of
``cuas bench gcs``.
"""

from __future__ import annotations

import gc
import math
import os
import socket
import sys
import time
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Sequence, TextIO

import numpy as np

from policies import orders as O
from policies.script_source import ScriptSource
from policies.standing_orders import NO_TRACK, StandingOrders
from gcs import console as C
from sim_vehicles.ticks import Link, TickData
from sim_vehicles.errors import LinkError, TrialChanged
from sim_vehicles.protocol import codec
from sim_vehicles.protocol.tlog import TlogWriter
from policies.drone import observe
from policies.stack import Decision, DecisionStack
from policies.supervision import Source
from policies.tracks import TrackArrays, from_tracker
from sim_vehicles.errors import UserError
from sim_vehicles.scenario import Scenario
from sim_vehicles.world import AllyActions
from policies.evaluate import load_drone_policy
from policies.rollout import make_tracker
from gcs.store import TrialStore

SETPOINT_MSGID = 84  # SET_POSITION_TARGET_LOCAL_NED
WAIT_SLICE_S = 0.5  # real time: how long to wait for a tick before looking at the links again
SOURCE_NAMES = {int(s): s.name.lower() for s in Source}
QUERIES = (O.Status, O.Tracks, O.Help)  # commands that change nothing: answered, not recorded


# -- the blue link's tlog and the latency probe ---------------------------------------------


class TlogTap:
    """A socket stand-in for the link: forwards every call, logs the traffic, times the tick.

    ``last_recv_s``: ``perf_counter`` of the last datagram read; ``last_setpoint_s``: of the
    last datagram sent that starts with a SET_POSITION_TARGET_LOCAL_NED.
    """

    def __init__(self, sock: socket.socket) -> None:
        self._sock = sock
        self.tlog: TlogWriter | None = None
        self.last_recv_s = 0.0
        self.last_setpoint_s = 0.0
        self.last_recv_cpu_s = 0.0  # the same instants in this thread's CPU time
        self.last_setpoint_cpu_s = 0.0

    def recvfrom(self, n: int):
        data, addr = self._sock.recvfrom(n)
        self.last_recv_s = time.perf_counter()
        self.last_recv_cpu_s = time.thread_time()
        if self.tlog is not None:
            self.tlog.write(data)
        return data, addr

    def sendto(self, data: bytes, addr) -> int:
        r = self._sock.sendto(data, addr)
        if len(data) > 9 and data[0] == 0xFD and data[7] == SETPOINT_MSGID and data[8] == 0 and data[9] == 0:
            self.last_setpoint_s = time.perf_counter()
            self.last_setpoint_cpu_s = time.thread_time()
        if self.tlog is not None:
            self.tlog.write(data)
        return r

    def __getattr__(self, name: str):
        return getattr(self._sock, name)


def tap_link(link) -> list[TlogTap]:
    """Put ``TlogTap``s on a ``MavlinkLink``'s sockets (its data socket first); [] for other links."""
    taps = []
    for attr in ("sock", "ctrl"):
        s = getattr(link, attr, None)
        if isinstance(s, socket.socket):
            tap = TlogTap(s)
            setattr(link, attr, tap)
            taps.append(tap)
    return taps


# -- fused tracks for third-party clients ----------------------------------------------------


ADSB_FLAGS = 1 | 2 | 4 | 8 | 16  # coords, altitude, heading, velocity, callsign valid
ADSB_EMITTER_UAV = 14
ADSB_COMPID = 156  # MAV_COMP_ID_ADSB: the GCS's "ADS-B receiver" component of the fused tracks
ICAO_BASE = 0x7C0000  # track id k is ICAO address ICAO_BASE + k (a real-aircraft block, so clients trust emitter_type)


class AdsbMirror:
    """Sends the confirmed tracks as ADSB_VEHICLE (and a GCS HEARTBEAT) to other MAVLink clients.

    MAVProxy's ``adsb`` module, QGroundControl or any pymavlink client listening at one of the
    ``targets`` (``udpin:HOST:PORT``) shows them. Sent unsigned (those clients do not hold the
    link's key), from sysid 255, at most ``rate_hz`` times a second of wall time.
    """

    def __init__(self, targets: Sequence[tuple[str, int]], *, rate_hz: float = 2.0, bind_host: str | None = None) -> None:
        self.targets = [tuple(t) for t in targets]
        self.min_interval_s = 1.0 / rate_hz if rate_hz > 0 else 0.0
        self.d = codec.dialect()
        self.mav = codec.make_mav(codec.GCS_SYSID, ADSB_COMPID, None)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        if bind_host is None:  # loopback unless a target is elsewhere (then the flag asked for it)
            local = all(str(h) == "localhost" or str(h).startswith("127.") for h, _ in self.targets)
            bind_host = "127.0.0.1" if local else "0.0.0.0"
        self.sock.bind((bind_host, 0))
        self.sock.setblocking(False)
        self._last = -math.inf
        self._last_hb = -math.inf
        self.sent = 0

    def update(self, tracks: TrackArrays, *, force: bool = False) -> bool:
        now = time.monotonic()
        if not self.targets or (not force and now - self._last < self.min_interval_s):
            return False
        self._last = now
        d = self.d
        msgs = []
        if now - self._last_hb >= 1.0:
            self._last_hb = now
            msgs.append(d.MAVLink_heartbeat_message(d.MAV_TYPE_ADSB, d.MAV_AUTOPILOT_INVALID, 0, 0, d.MAV_STATE_ACTIVE, 3))
        if len(tracks):
            lat, lon = codec.local_to_geodetic(tracks.pos_m)
            v = tracks.vel_m_s
            hdg = (np.degrees(np.arctan2(v[:, 0], v[:, 1])) % 360.0) * 100.0
            spd = np.hypot(v[:, 0], v[:, 1]) * 100.0
            alt_mm = int((codec.ORIGIN_ALT_M + codec.FLIGHT_ALT_M) * 1000)
            for k in range(len(tracks)):
                tid = int(tracks.ids[k])
                msgs.append(d.MAVLink_adsb_vehicle_message(
                    ICAO_BASE + tid % 0x240000, int(round(lat[k] * 1e7)), int(round(lon[k] * 1e7)),
                    d.ADSB_ALTITUDE_TYPE_GEOMETRIC, alt_mm, int(hdg[k]) % 36000, min(int(spd[k]), 65535), 0,
                    f"T{tid}"[:8].encode(), ADSB_EMITTER_UAV, 0, ADSB_FLAGS, 0))
        buf = b""
        for m in msgs:
            p = codec.pack(self.mav, m)
            if buf and len(buf) + len(p) > 1400:
                self._send(buf)
                buf = b""
            buf += p
        if buf:
            self._send(buf)
        self.sent += len(msgs)
        return True

    def _send(self, buf: bytes) -> None:
        for t in self.targets:
            try:
                self.sock.sendto(buf, t)
            except OSError:
                pass  # a client that went away must never stop the loop

    def close(self) -> None:
        self.sock.close()


# -- what the GCS saw, for the trajectory plot ------------------------------------------------


class Picture:
    """Ally telemetry and confirmed tracks of every tick, for ``sim_vehicles.plot``."""

    def __init__(self) -> None:
        self.allies: list[np.ndarray] = []
        self.track_ids: list[np.ndarray] = []
        self.track_pos: list[np.ndarray] = []
        self.killed: set[int] = set()

    def record(self, tick: TickData, tracks: TrackArrays) -> None:
        a = tick.allies
        self.allies.append(np.where(a.functional[:, None], a.pos_m, np.nan))
        self.track_ids.append(tracks.ids)
        self.track_pos.append(tracks.pos_m)

    def plot(self, params, path: str | Path, title: str) -> Path | None:
        # deferred: matplotlib only when a plot is drawn
        from sim_vehicles.plot import Trajectory, plot_trajectory

        if not self.allies:
            return None
        t = len(self.allies)
        ids = np.unique(np.concatenate(self.track_ids)) if self.track_ids else np.zeros(0, dtype=np.int64)
        traj = Trajectory(params)
        pos = np.full((t, ids.size, 2), np.nan)
        alive = np.zeros((t, ids.size), dtype=bool)
        last = np.full(ids.size, -1)
        for k in range(t):
            cols = np.searchsorted(ids, self.track_ids[k])
            pos[k, cols] = self.track_pos[k]
            alive[k, cols] = True
            last[cols] = k
        alive[-1] = True
        for j in np.flatnonzero(np.isin(ids, list(self.killed))):  # a cross where assessed destroyed, not where dropped
            alive[last[j]:, j] = False
        n_max = max(a.shape[0] for a in self.allies)
        for k in range(t):
            a = self.allies[k]
            if a.shape[0] < n_max:
                a = np.vstack((a, np.full((n_max - a.shape[0], 2), np.nan)))
            traj.record_arrays(a, pos[k], alive[k])
        return plot_trajectory(traj, path, title)


# -- the live status line -------------------------------------------------------------------


class StatusLine:
    """One line, rewritten in place on a terminal (4 Hz), a plain line every ``every_s`` otherwise."""

    def __init__(self, out: TextIO | None = None, *, every_s: float | None = None, enabled: bool = True,
                 inplace: bool | None = None) -> None:
        self.out = sys.stderr if out is None else out
        self.tty = bool(getattr(self.out, "isatty", lambda: False)()) if inplace is None else inplace
        self.every_s = every_s if every_s is not None else (0.25 if self.tty else 5.0)
        self.enabled = enabled
        self._last = -math.inf
        self._width = 0

    def show(self, text: str, *, force: bool = False) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        if not force and now - self._last < self.every_s:
            return
        self._last = now
        try:
            if self.tty:
                pad = max(0, self._width - len(text))
                self.out.write("\r" + text + " " * pad)
                self._width = len(text)
            else:
                self.out.write(text + "\n")
            self.out.flush()
        except (OSError, ValueError):
            pass

    def say(self, text: str) -> None:
        """A message on a line of its own (the status line is redrawn after it); shown even when disabled."""
        try:
            if self.tty and self._width:
                self.out.write("\r" + " " * self._width + "\r")
                self._width = 0
            self.out.write(text + "\n")
            self.out.flush()
        except (OSError, ValueError):
            pass
        self._last = -math.inf

    def end(self) -> None:
        if self.enabled and self.tty and self._width:
            try:
                self.out.write("\n")
                self.out.flush()
            except (OSError, ValueError):
                pass
            self._width = 0


# -- the station ----------------------------------------------------------------------------


class _Quit(Exception):
    """The operator quit while the station waited for a tick."""


@dataclass(frozen=True, kw_only=True)
class StationConfig:
    """How the ground station runs (the ``cuas gcs`` / ``cuas run`` flags)."""

    tactic: str = "closest"
    """Tactics layer: ``closest`` (the paper's rule) or ``threat`` (threat-weighted assignment)."""
    policy: str = "heuristic"
    """Drone layer: ``heuristic``, ``pretrained`` or a checkpoint file."""
    record: str | None = "runs"
    """Trial store directory (samples, interventions, demonstrations, tlogs); None: record nothing."""
    tlog: bool = True
    """Write the blue link's tlog of every recorded trial under ``RECORD/tlogs/``."""
    plot: bool = True
    """Write the trajectory PNG (what the GCS saw) of every trial under ``RECORD/plots/``."""
    mirror: tuple[tuple[str, int], ...] = ()
    """Clients that get the fused tracks as ADSB_VEHICLE."""
    status: bool = True
    """Print the one-line live status on stderr."""
    status_every_s: float | None = None
    """How often; None: 4 Hz rewritten in place on a terminal, every 5 s as lines otherwise.
    With an interactive console on the same terminal the status is never rewritten in place
    (it would clobber the line being typed): a line every ``status_every_s``."""
    console_tty: bool = False
    """The operator types on this terminal (``--console`` on a TTY)."""
    max_ticks: int | None = None
    """Stop a trial after this many ticks (outcome ``stopped``); None: to the end."""


@dataclass
class TrialResult:
    """How one trial ended, and where its records went."""

    outcome: str  # success | defeat | timeout | aborted (quit) | stopped (max_ticks) | interrupted (another trial on the link)
    ticks: int
    neutralized: int
    allies_lost: int
    interventions: int
    seed: int | None
    trial_id: int | None = None
    record: str | None = None
    tlog: str | None = None
    png: str | None = None
    clock: str = "lockstep"
    wall_s: float = 0.0
    lost_links: list = field(default_factory=list)
    reassigned: int = 0
    loop_ms: list = field(default_factory=list)
    loop_cpu_ms: list = field(default_factory=list)
    scenario: str | None = None
    allies: int = 0
    interrupted_by: str | None = None  # why an ``interrupted`` trial ended

    def as_dict(self) -> dict:
        d = {k: getattr(self, k) for k in ("outcome", "ticks", "neutralized", "allies_lost", "interventions",
                                           "seed", "trial_id", "record", "tlog", "png", "clock", "wall_s",
                                           "lost_links", "reassigned", "scenario", "allies", "interrupted_by")}
        if self.loop_ms:  # the loop's latency: last datagram of a tick in -> its last setpoint out
            q = np.percentile(self.loop_ms, [50, 99])
            d.update(loop_ms_p50=round(float(q[0]), 3), loop_ms_p99=round(float(q[1]), 3),
                     loop_ms_max=round(float(max(self.loop_ms)), 3))
        return d


class Station:
    """Link -> tracker -> supervision/tactics/drone layer -> setpoints and effector commands."""

    def __init__(
        self,
        link: Link,
        scenario: Scenario,
        config: StationConfig = StationConfig(),
        *,
        sources: C.Sources | None = None,
        viewer=None,
        out: TextIO | None = None,
        status_out: TextIO | None = None,
        store=None,
    ) -> None:

        if config.tactic not in ("closest", "threat"):
            raise UserError(f"--tactic {config.tactic!r}: not one of closest, threat")
        if config.policy not in ("heuristic", "pretrained", "away") and not Path(config.policy).is_file():
            raise UserError(f"--policy {config.policy!r}: not heuristic, pretrained, nor a checkpoint file")
        self.link = link
        self.scenario = scenario
        self.params = scenario.params
        self.config = config
        try:
            ai, self.obs_velocity = load_drone_policy(config.policy, scenario)
        except UserError:
            raise
        except Exception as exc:  # a file that is not a checkpoint of ours
            raise UserError(f"--policy {config.policy}: cannot load the checkpoint ({exc})") from None
        self._ai = ai
        self._build = lambda sc: (DecisionStack(sc.params, ai, tactic=config.tactic, obs_velocity=self.obs_velocity),
                                  lambda: make_tracker(sc))
        self.stack, self._make_tracker = self._build(scenario)
        self.sources = sources if sources is not None else C.Sources([])
        self.viewer = viewer
        self.out = sys.stdout if out is None else out
        self.line = StatusLine(status_out, enabled=config.status, every_s=config.status_every_s,
                               inplace=False if config.console_tty else None)
        self.mirror = AdsbMirror(config.mirror) if config.mirror else None
        self.taps = tap_link(link)
        self.store = store
        if self.store is None and config.record is not None:

            self.store = TrialStore(config.record)
        self.quit = False
        self.paused = False
        self.realtime = bool(getattr(link, "realtime", False))
        self.take_over = False  # the next trial takes over the link's newer trial (real time) instead of a reset
        self.change: str | None = None  # why the last trial was interrupted
        self.loop_ms: list[float] = []  # per tick: last datagram in -> last setpoint out (MAVLink only)
        self.loop_cpu_ms: list[float] = []  # the same span in this thread's CPU time

    # -- one trial ------------------------------------------------------------------------

    def run_trial(self, seed: int | None) -> TrialResult | None:
        """Play one trial to its end (or to ``quit``) and return how it ended. After a trial that
        ended ``interrupted`` in real time, this one takes over the link's new trial (its seed is
        the swarm's) instead of resetting; None if the operator quit while waiting for it."""
        wall0 = time.monotonic()
        if self.take_over and hasattr(self.link, "adopt"):
            self.take_over = False
            try:
                tick = self._adopt()
            except _Quit:
                return None
            info = getattr(self.link, "swarm", None)
            seed = info.seed if info is not None else None
        else:
            tick = self.link.reset(seed)
        self.change = None
        self.realtime = bool(getattr(self.link, "realtime", False))
        self._follow_scenario()
        self._begin(tick, seed)
        # the cyclic garbage collector runs between ticks (after_tick), never inside one
        gc.collect()
        gc.freeze()
        gc_was = gc.isenabled()
        gc.disable()
        try:
            while not tick.status.done and not self.quit:
                if self.config.max_ticks is not None and tick.status.tick > self.config.max_ticks:  # K ticks played
                    break
                actions = self.on_tick(tick)
                while self.paused and not self.quit and not self.realtime:
                    self.after_tick()
                    self._idle(tick)
                if self.quit:
                    break
                self._last_tick = tick
                try:
                    tick = self._step(actions)
                except _Quit:
                    break
                except TrialChanged as exc:
                    self.change = str(exc)
                    self.take_over = self.realtime
                    break
            self.on_end(tick)
        except BaseException:
            self._abort(tick)
            raise
        finally:
            if gc_was:
                gc.enable()
            gc.unfreeze()
        return self._finish(tick, seed, time.monotonic() - wall0)

    def _step(self, actions: AllyActions) -> TickData:
        """Send the tick's commands and get the next tick; the loop latency is measured here."""
        taps = self.taps
        t_in = cpu_in = None
        if taps:
            last = max(taps, key=lambda t: t.last_recv_s)
            t_in, cpu_in = last.last_recv_s, last.last_recv_cpu_s
        link = self.link
        wait = getattr(type(link), "wait_tick", None)
        self._sent = None
        if self.realtime and wait is not None:
            # real time: the bookkeeping runs between sending the setpoints and the next tick
            def wait_after_send(after: int, timeout_s: float | None = None) -> TickData:
                self._sent = self._last_setpoint()
                self.after_tick()
                return self._wait_realtime(wait, after)

            link.wait_tick = wait_after_send  # type: ignore[attr-defined]
            try:
                tick = link.step(actions)
            finally:
                del link.wait_tick  # type: ignore[attr-defined]
        else:
            self.after_tick()
            tick = link.step(actions)
            self._sent = self._last_setpoint()
        if t_in is not None and self._sent is not None and self._sent[0] >= t_in:
            self.loop_ms.append((self._sent[0] - t_in) * 1000.0)
            self.loop_cpu_ms.append((self._sent[1] - cpu_in) * 1000.0)
        return tick

    def _wait_realtime(self, wait, after: int) -> TickData:
        """The next tick of a real-time swarm, however long it takes.

        While no tick comes, the station watches the links (allies whose heartbeats stop are
        marked lost after 3 s), answers the console, and waits on; the status line says the swarm
        is silent once no tick came for three tick periods (and at least 2 s). A newer trial on
        the link ends the wait (``TrialChanged``, from the link).
        """
        link = self.link
        last = self._last_tick
        t0 = time.monotonic()
        info = getattr(link, "swarm", None)
        period_s = self.params.dt_s / info.speedup if info is not None and info.realtime else self.params.dt_s
        while True:
            try:
                return wait(link, after, WAIT_SLICE_S)
            except TrialChanged:
                raise
            except LinkError:
                pass
            if last is not None:
                if self.n and hasattr(link, "heartbeat_states"):
                    up, since = link.heartbeat_states(self.n)
                    self._links(int(last.status.tick), up, last.allies.functional, last.allies.pos_m, since)
                self._commands(last)
                if self.quit:
                    raise _Quit()
                silent_s = time.monotonic() - t0
                if silent_s >= max(3 * period_s, 2.0):
                    self.line.show(f"tick {last.status.tick} | no tick from the swarm for {silent_s:.0f} s | "
                                   f"allies up {int(self.link_was_up.sum())}/{self.n}")

    def _last_setpoint(self) -> tuple[float, float] | None:
        if not self.taps:
            return None
        t = max(self.taps, key=lambda t: t.last_setpoint_s)
        return t.last_setpoint_s, t.last_setpoint_cpu_s

    def _adopt(self) -> TickData:
        """Real time: the link's newer trial, from its first complete tick (console answered meanwhile)."""
        while True:
            try:
                return self.link.adopt(timeout_s=WAIT_SLICE_S)  # type: ignore[attr-defined]
            except TrialChanged:
                continue  # yet another trial came meanwhile: take that one
            except LinkError:
                if self._last_tick is not None:
                    self._commands(self._last_tick)
                if self.quit:
                    raise _Quit() from None

    def _follow_scenario(self) -> None:
        """Fly the scenario the swarm announced for this trial (its parameters: ranges, restricted
        area, radars); the decision stack and tracker follow when it is not the station's."""
        info = getattr(self.link, "swarm", None)
        if info is None or info.scenario == self.scenario:
            return
        if self.scenario is not None:
            self.line.say(f"cuas gcs: the swarm runs {info.scenario.name} now (was {self.scenario.name}); following it")
        self.scenario = info.scenario
        self.params = info.scenario.params
        self.stack, self._make_tracker = self._build(info.scenario)
        if self.viewer is not None and hasattr(self.viewer, "set_params"):
            self.viewer.set_params(self.params)

    def _begin(self, tick: TickData, seed: int | None) -> None:
        n = len(tick.allies)
        self.n = n
        for src in getattr(self.sources, "sources", []):  # a script plays again from its first line each trial
            if isinstance(src, ScriptSource):
                rewind = getattr(src, "rewind", None)
                if rewind is not None:
                    rewind()
                else:
                    src._next = 0
        self.sources.set_drones(n)
        self.stack.reset()
        self.tracker = self._make_tracker()
        self.orders = StandingOrders(n)
        self.fire = np.zeros((n, 4), dtype=bool)  # one-shot operator fire orders (emp, jam, spoof, hack)
        self.reward_h = np.zeros(n)
        self.prev: tuple[TickData, Decision, np.ndarray] | None = None
        self.link_was_up = np.asarray(tick.allies.link_up, dtype=bool).copy()  # not heard yet is not "lost"
        self.lost_links: list[dict] = []
        self.reassigned = 0
        self.interventions = 0
        self.quit = False
        self.paused = False
        self.loop_ms = []
        self.loop_cpu_ms: list[float] = []
        self.picture = Picture()
        self.tracks = TrackArrays.empty()
        self.full_tracks = None
        self.decision: Decision | None = None
        self._pending: tuple[TickData, Decision] | None = None
        self._last_tick: TickData | None = tick
        self.rec = None
        self.tlog_path: Path | None = None
        self.seed = seed
        if self.store is not None:
            root = Path(self.store.root) if hasattr(self.store, "root") else Path(self.config.record or "runs")
            if self.config.tlog and self.taps:
                stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%S.%fZ")
                self.tlog_path = root / "tlogs" / f"{stamp}-{self.scenario.name}-s{seed}-{os.getpid()}.tlog"
                w = TlogWriter(self.tlog_path)
                for t in self.taps:
                    t.tlog = w
            self.rec = self.store.begin_trial(
                scenario=self.scenario.name, seed=seed, tactic=self.config.tactic, policy=self.config.policy,
                tlog_path=str(self.tlog_path) if self.tlog_path else None,
                info={"clock": "realtime" if self.realtime else "lockstep", "allies": n, **self._swarm_ids()},
            )

    def _swarm_ids(self) -> dict:
        """The swarm's and its trial's identity on the link, for the trial record."""
        info = getattr(self.link, "swarm", None)
        if info is None:
            return {}
        return {"swarm_session": info.session, "swarm_trial": info.trial, "sensors": info.n_sensors}

    # -- the tick -----------------------------------------------------------------------------

    def on_tick(self, tick: TickData) -> AllyActions:
        """This tick's commands from this tick's data; ``after_tick`` does the rest."""
        p = self.params
        a = tick.allies
        self.full_tracks = self.tracker.step(tick.t_s, tick.scans, a.pos_m[a.functional])
        tracks = from_tracker(self.full_tracks)
        self.tracks = tracks
        self._commands(tick)
        self._lost_links(tick)
        live = self.stack.live_tracks(tracks)
        self.orders.to_supervisor(self.stack.supervisor, live.ids, live.pos_m, a.pos_m,
                                  v_max_m_s=p.v_sr_max_m_s, dt_s=p.dt_s, center_m=p.p_ra_m)
        actions, dec = self.stack.act(tick, tracks)
        if self.fire.any():
            ok = a.functional & a.link_up
            for j, name in enumerate(O.EFFECTORS):
                getattr(actions, name)[:] |= self.fire[:, j] & ok
            dec.fired |= self.fire.any(axis=1) & ok
            self.fire[:] = False
        if self.paused:  # real time: the swarm's clock cannot be stopped, so the drones hold still
            actions.speed_ratio[:] = 0.0
        self.decision = dec
        self._pending = (tick, dec)
        return actions

    def after_tick(self) -> None:
        """What the tick's setpoints do not wait for: records, picture, mirror, viewer, status.

        In real time it runs once the setpoints are sent, while the swarm computes the next tick.
        """
        if self._pending is None:
            return
        tick, dec = self._pending
        self._pending = None
        self._record(tick, dec)
        self.picture.record(tick, self.stack.live_tracks(self.tracks))
        if self.mirror is not None:
            self.mirror.update(self.tracks)
        self._view(tick, dec)
        self._status(int(tick.status.tick), tick)
        k = int(tick.status.tick)
        gc.collect(2 if k % 200 == 0 else 0)

    def on_end(self, tick: TickData) -> None:
        """The final tick (no commands): close the last samples, draw the last frame."""
        self.after_tick()
        self.full_tracks = self.tracker.step(tick.t_s, tick.scans, tick.allies.pos_m[tick.allies.functional])
        self.tracks = from_tracker(self.full_tracks)
        self._record(tick, None)
        self.picture.record(tick, self.stack.live_tracks(self.tracks))
        if self.mirror is not None:
            self.mirror.update(self.tracks, force=True)
        if self.viewer is not None:
            self._view(tick, self.decision)
            self.viewer.flush()

    def _idle(self, tick: TickData) -> None:
        """Paused in lockstep: keep the link alive and the console answered."""
        pump = getattr(self.link, "pump", None)
        if pump is not None:
            pump(0.05)
        else:
            time.sleep(0.05)
        self._commands(tick)
        self._status(int(tick.status.tick), tick)

    # -- operator commands ----------------------------------------------------------------------

    def _commands(self, tick: TickData) -> None:
        k = int(tick.status.tick)
        try:
            cmds = self.sources.poll(k, tick.t_s)
        except Exception as exc:  # a source must never take the loop down
            self.line.say(f"cuas gcs: command source failed ({exc})")
            return
        for cmd in cmds:
            try:
                self._apply(cmd, tick)
            except (O.CommandError, UserError, ValueError, IndexError) as exc:
                self.line.say(f"? {exc}")

    def _apply(self, cmd: O.Command, tick: TickData) -> None:
        k = int(tick.status.tick)
        a = tick.allies
        i = cmd.index
        if i is not None and not 0 <= i < self.n:
            raise O.CommandError(f"no drone {cmd.drone} (drones are 1..{self.n}); {O.USAGE[cmd.kind]}")
        if isinstance(cmd, O.Status):
            self._say(self._status_text(tick))
            return
        if isinstance(cmd, O.Tracks):
            t = self.tracks
            self._say(C.format_tracks(t.ids, t.pos_m, vel_m_s=t.vel_m_s, payload=t.payload, center_m=self.params.p_ra_m))
            return
        if isinstance(cmd, O.Help):
            self._say(O.help_text(cmd.topic))
            return
        if self.orders.apply(cmd, a.pos_m):
            pass
        elif isinstance(cmd, O.Fire):
            self.fire[i, O.EFFECTORS.index(cmd.effector)] = True
        elif isinstance(cmd, O.Reward):
            self.reward_h[i] = float(cmd.value)
        elif isinstance(cmd, O.Pause):
            self.paused = True
            self.line.say("paused" + (" (real time: the drones hold still until resume)" if self.realtime else ""))
        elif isinstance(cmd, O.Resume):
            self.paused = False
            self.line.say("resumed")
        elif isinstance(cmd, O.Demo):
            if self.rec is not None:
                ok = self.rec.demo_start(k) if cmd.action == "start" else self.rec.demo_stop(k)
                if not ok:
                    self._say(f"demo {cmd.action}: " + ("already recording" if cmd.action == "start" else "not recording"))
            else:
                self._say("demo: nothing is recorded (--no-record)")
        elif isinstance(cmd, O.Quit):
            self.quit = True
        self.interventions += 1
        if self.rec is not None:
            self.rec.add_intervention(k, cmd.text or cmd.kind, cmd.kind, drone=cmd.drone)

    def _say(self, text: str) -> None:
        """A console reply (status, tracks, help) on the console's output."""
        if self.out is self.line.out:
            self.line.say(text)
            return
        try:
            self.out.write(text + "\n")
            self.out.flush()
        except (OSError, ValueError):
            pass

    # -- lost links -----------------------------------------------------------------------------

    def _lost_links(self, tick: TickData) -> None:
        a = tick.allies
        self._links(int(tick.status.tick), a.link_up, a.functional, a.pos_m, a.since_heartbeat_s)

    def _links(self, k: int, link_up: np.ndarray, functional: np.ndarray, pos_m: np.ndarray,
               since_s: np.ndarray) -> None:
        """Lost and found links: events, messages, and the operator's orders of a lost drone moved."""
        link_up = np.asarray(link_up, dtype=bool)
        if link_up.shape != self.link_was_up.shape:  # not this trial's fleet (never from one link's trial)
            return
        up = link_up & functional
        newly = np.flatnonzero(self.link_was_up & ~up & functional)
        back = np.flatnonzero(~self.link_was_up & up)
        self.link_was_up = link_up.copy()
        a_pos = np.asarray(pos_m, dtype=float)
        o = self.orders
        for i in newly.tolist():
            note = {"tick": k, "drone": i + 1, "event": "lost"}
            msg = f"D{i + 1}: link lost (no heartbeat for {since_s[i]:.1f} s), out of the assignment"
            if o.designation[i] is not None:
                free = up & ~o.designated & ~o.flown
                free[i] = False
                if free.any():
                    d = np.where(free, np.hypot(*(a_pos - a_pos[i]).T), np.inf)
                    j = int(np.argmin(d))
                    o.designation[j], o.locked[j] = o.designation[i], o.locked[i]
                    o.mode[j] = 0
                    note["to"] = j + 1
                    msg += f"; its target ({o.designation[i]}) goes to D{j + 1}"
                    self.reassigned += 1
                o.designation[i] = None
                o.locked[i] = NO_TRACK
            self.lost_links.append(note)
            self.line.say(msg)
        for i in back.tolist():
            self.lost_links.append({"tick": k, "drone": i + 1, "event": "back"})
            self.line.say(f"D{i + 1}: link back")

    # -- records ----------------------------------------------------------------------------------

    def _record(self, tick: TickData, dec: Decision | None) -> None:
        """Close the previous tick's transitions with this tick's data, then commit the tick."""
        if self.rec is None:
            self.prev = None
            return
        k = int(tick.status.tick)
        if self.prev is not None:
            t0, d0, rh0 = self.prev
            a = tick.allies
            live = self.stack.live_tracks(self.tracks)
            i = np.flatnonzero(d0.has_target & a.functional)
            if i.size:
                tid = d0.target_id[i]
                row = live.index_of(tid)
                gained = tick.status.neutralized > t0.status.neutralized
                killed = np.isin(tid, np.asarray(sorted(self.stack.dead_ids), dtype=np.int64)) | (
                    (row < 0) & d0.fired[i] & gained)
                keep = (row >= 0) | killed
                i, row, killed = i[keep], row[keep], killed[keep]
            if i.size:
                rel2 = np.zeros((i.size, 2))
                vel2 = np.zeros((i.size, 2))
                alive = row >= 0
                rel2[alive] = live.pos_m[row[alive]] - a.pos_m[i[alive]]
                vel2[alive] = live.vel_m_s[row[alive]]
                obs2 = observe(rel2, vel2 if self.obs_velocity else None)
                rew = np.asarray(tick.status.ally_rewards, dtype=float).reshape(-1)
                rew = rew[i] if rew.shape[0] == a.pos_m.shape[0] else np.full(i.size, tick.status.team_reward)
                done = killed | (tick.status.outcome in ("success", "defeat"))
                self.rec.add_samples(int(t0.status.tick), i, d0.obs[i], d0.action[i], rew, obs2, done,
                                     d0.motion_source[i].astype(np.int64), rh0[i])
            self.picture.killed.update(int(x) for x in self.stack.dead_ids)
        self.prev = (tick, dec, self.reward_h.copy()) if dec is not None else None
        self.reward_h[:] = 0.0
        self.rec.end_tick(k)

    def _abort(self, tick: TickData) -> None:
        """An exception ends the trial: keep what was recorded, mark it."""
        if self.rec is not None:
            try:
                self.rec.finish("aborted", ticks=int(tick.status.tick))
            except Exception:
                pass
        self._close_tlog()

    def _close_tlog(self) -> None:
        w = None
        for t in self.taps:
            w = w or t.tlog
            t.tlog = None
        if w is not None:
            w.close()

    def _finish(self, tick: TickData, seed: int | None, wall_s: float) -> TrialResult:
        st = tick.status
        self._status(int(st.tick), tick, force=True)  # the status line always ends on the trial's last tick
        self.line.end()
        ticks = int(st.tick - 1)  # the ticks the world advanced (reset delivers tick 1), as in policies.rollout
        if self.change is not None:
            outcome = "interrupted"
        else:
            outcome = str(st.outcome) if st.outcome is not None else ("aborted" if self.quit else "stopped")
        res = TrialResult(
            outcome=outcome, ticks=ticks, neutralized=int(st.neutralized), allies_lost=int(st.allies_lost),
            interventions=self.interventions, seed=seed, clock="realtime" if self.realtime else "lockstep",
            wall_s=round(wall_s, 3), lost_links=list(self.lost_links), reassigned=self.reassigned,
            loop_ms=list(self.loop_ms), loop_cpu_ms=list(self.loop_cpu_ms),
            scenario=self.scenario.name, allies=self.n, interrupted_by=self.change,
        )
        self._close_tlog()
        if self.rec is not None:
            res.trial_id = int(self.rec.trial_id)
            res.record = str(Path(self.store.root) / "trials.sqlite") if hasattr(self.store, "root") else None
            res.tlog = str(self.tlog_path) if self.tlog_path else None
            extra = {"interrupted_by": self.change} if self.change is not None else {}
            self.rec.finish(outcome, ticks=ticks, neutralized=res.neutralized, allies_lost=res.allies_lost,
                            interventions=res.interventions, lost_links=res.lost_links, reassigned=res.reassigned,
                            clock=res.clock, wall_s=res.wall_s, **extra)
            if self.config.plot:
                root = Path(self.store.root) if hasattr(self.store, "root") else Path(self.config.record or "runs")
                png = root / "plots" / f"trial-{res.trial_id}.png"
                title = (f"{self.scenario.name}, seed {seed}, {self.config.tactic}/{self.config.policy}"
                         f"{', operator' if res.interventions else ''}: {outcome} after {ticks} ticks\n"
                         "allies from telemetry, enemies as the GCS tracked them")
                try:
                    res.png = str(self.picture.plot(self.params, png, title))
                except Exception as exc:  # a plot must never lose the trial's record
                    self.line.say(f"cuas gcs: no trajectory plot ({exc})")
        return res

    # -- viewer and status ------------------------------------------------------------------------

    def _view(self, tick: TickData, dec: Decision | None) -> None:
        if self.viewer is None:
            return
        # deferred: meshcat only with --viz
        from gcs.viewer import Scene

        a = tick.allies
        ft = self.full_tracks
        conf = np.asarray(ft.confirmed, dtype=bool) if ft is not None and len(ft) else np.zeros(0, dtype=bool)
        try:
            self.viewer.update(Scene(
                t_s=tick.t_s, ally_pos_m=a.pos_m, ally_heading_rad=a.heading_rad,
                ally_functional=a.functional & a.link_up,
                track_ids=ft.ids[conf] if conf.size else None, track_pos_m=ft.pos_m[conf] if conf.size else None,
                track_cov=ft.pos_cov_m2[conf] if conf.size else None,
                track_payload=np.asarray(ft.payload)[conf] if conf.size else None,
                assignments=dec.target_id if dec is not None else None,
                ally_ids=np.asarray(a.sysid), ally_controller=self._controllers(), hud=self._hud(tick),
            ))
        except Exception as exc:  # the viewer is a window on the loop, never its master
            self.line.say(f"viewer: {exc}; viewer off")
            self.viewer = None

    def _hud(self, tick: TickData) -> str:
        """The viewer's heads-up line: tick, outcome so far, neutralized, allies up, orders in force."""
        a = tick.allies
        st = tick.status
        orders = self.orders.in_force()
        return (f"tick {st.tick} | {st.outcome or 'running'}{' (paused)' if self.paused else ''} | "
                f"neutralized {st.neutralized} | allies up {int((a.functional & a.link_up).sum())}/{len(a)} | "
                f"operator: {', '.join(orders) if orders else '-'}")

    def _controllers(self) -> list[str]:
        d = self.decision
        if d is None:
            return ["-"] * self.n
        src = np.maximum(d.motion_source, d.assign_source)
        return [SOURCE_NAMES.get(int(s), "-") for s in src]

    def _status_text(self, tick: TickData) -> str:
        a = tick.allies
        d = self.decision
        return C.format_status(int(tick.status.tick), tick.t_s, a.pos_m, a.functional, controller=self._controllers(),
                               target=d.target_id if d is not None else None, link_up=a.link_up,
                               paused=self.paused, demo=bool(self.rec is not None and self.rec.demo_active),
                               outcome=tick.status.outcome)

    def _status(self, k: int, tick: TickData, force: bool = False) -> None:
        if not self.line.enabled:
            return
        a = tick.allies
        up = int((a.functional & a.link_up).sum())
        d = self.decision
        op = "" if d is None else " ".join(f"D{i + 1}" for i in np.flatnonzero(
            (d.motion_source == Source.OPERATOR) | (d.assign_source == Source.OPERATOR)))
        lat = f" | loop {self.loop_ms[-1]:.1f} ms" if self.loop_ms else ""
        flags = (" PAUSED" if self.paused else "") + (" DEMO" if self.rec is not None and self.rec.demo_active else "")
        self.line.show(f"tick {k} t={tick.t_s:.0f}s | allies {up}/{len(a)} | tracks {len(self.tracks)} | "
                       f"neutralized {tick.status.neutralized} | operator: {op or '-'}{lat}{flags}", force=force)

    def close(self) -> None:
        self._close_tlog()
        if self.mirror is not None:
            self.mirror.close()
        if self.viewer is not None:
            try:
                self.viewer.close()
            except Exception:
                pass
        try:
            self.sources.close()
        except Exception:
            pass
