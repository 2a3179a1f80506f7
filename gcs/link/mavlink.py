"""The ground station's MAVLink link (``--link mavlink``): one UDP endpoint, state per sysid.

``MavlinkLink`` binds the GCS port (default 127.0.0.1:14550, sysid 255), learns every vehicle
from what it sends (allies sysid 1..200, ground radars 201.., the simulation clock 250), keeps
per-vehicle state (last telemetry, mode, armed, link up/down with the time since the last
heartbeat: lost after 3 s, found again when heartbeats return), sends the GCS heartbeat at
1 Hz, sends setpoints and commands (COMMAND_LONG with ACK tracking and bounded retries), and
drives the simulation clock.

Lockstep (default): ``step(commands)`` sends every ally's SET_POSITION_TARGET_LOCAL_NED and
CUAS_ALLY_COMMAND and every radar's CUAS_SENSOR_COMMAND stamped with the current tick, then a
CUAS_CLOCK step request, and waits for the tick's whole batch; a lost datagram is a timeout and
a retry with the same request id (the swarm answers a repeated id with the same batch).
Real time (``realtime=True``, or learnt from the swarm's reply to the reset): ``step(commands)``
sends the commands and returns the next tick the swarm produced by itself.

The fleet comes from the link. The swarm's clock announces what it runs (CUAS_SCENARIO: the
scenario with every parameter, the trial's seed, its allies and sensors, its speed), before every
trial and once a second; ``wait_for_swarm`` waits for it and ``swarm`` is what was announced for
the trial in play. A link made without a scenario never asks the swarm to change its own.
Every CUAS_TRIAL_STATUS names the swarm process (``session``) and its trial (``trial``): the
link plays one trial at a time, drops what belongs to an older one, and raises ``TrialChanged``
when a newer one appears (a restarted swarm, or someone else's reset); ``adopt`` takes it over.
A system id belongs to the address it is heard from until that address has been silent for
``LOST_AFTER_S``: the same sysids from a second swarm sending to this port are ignored (counted,
logged once) while the first one runs.
"""

from __future__ import annotations

import select
import socket
import sys
import time
import zlib
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from sim_vehicles.ticks import (GR_CODE, SLOT_BITS, SLOT_CODES, STATUS_BITS, TickData, TrialStatus, assemble_tick,
                                 tick_data_from_wire)
from sim_vehicles.errors import LinkError, TrialChanged
from sim_vehicles.protocol import codec
from sim_vehicles.protocol.busypoll import DEFAULT_BUDGET_S, BusyPoll
from sim_vehicles.errors import ConfigError
from sim_vehicles.scenario import Scenario, load_scenario, scenario_from_text
from sim_vehicles.world import AllyActions

LOST_AFTER_S = 3.0
TYPE_MASK_VELOCITY = 1 | 2 | 4 | 64 | 128 | 256 | 1024  # ignore position, acceleration, yaw; use velocity and yaw rate
MAX_DATAGRAM = 1400
BURST_POLL_S = 0.0003  # while a batch arrives, how often the main socket is read
BULK_MIN = 10  # datagrams in a burst from which the bulk receive path costs less (machine A: ~10)
ID_HEARTBEAT, ID_ATTITUDE, ID_LPN, ID_ACK, ID_PARAM_VALUE = 0, 30, 32, 77, 22
ID_DET, ID_ALLY, ID_SENSOR, ID_STATUS, ID_SCENARIO = 54000, 54001, 54002, 54006, codec.ID_SCENARIO
STATE_REALTIME = 4  # CUAS_TRIAL_STATUS.state of a swarm that ticks by itself
KEEP_ANNOUNCED = 8  # trials whose announcement is kept


@dataclass
class VehicleState:
    """What the GCS knows of one system."""

    sysid: int
    compid: int = 0
    addr: tuple | None = None
    last_heard: float = -1e9  # monotonic seconds of the last datagram from ``addr``
    last_heartbeat: float = -1e9  # monotonic seconds
    mav_type: int = -1
    autopilot: int = -1
    mode: int = -1
    armed: bool = False
    system_status: int = 0
    last: dict = field(default_factory=dict)  # message name -> last message
    params: dict = field(default_factory=dict)

    @property
    def since_heartbeat_s(self) -> float:
        return time.monotonic() - self.last_heartbeat

    @property
    def link_up(self) -> bool:
        return self.since_heartbeat_s < LOST_AFTER_S

    def local_position_ned(self) -> tuple[float, ...] | None:
        """(x, y, z, vx, vy, vz) of the last LOCAL_POSITION_NED (kept as payload bytes)."""
        m = self.last.get("LOCAL_POSITION_NED")
        if m is None:
            return None
        r = np.frombuffer(m, dtype=LPN_DTYPE)[0]
        return tuple(float(r[k]) for k in ("x", "y", "z", "vx", "vy", "vz"))

    @property
    def mode_name(self) -> str:
        return codec.MODE_NAMES.get(self.mode, str(self.mode))


# wire layouts of the per-tick messages (checked against the dialect at start)
LPN_DTYPE = np.dtype([("time_boot_ms", "<u4"), ("x", "<f4"), ("y", "<f4"), ("z", "<f4"),
                      ("vx", "<f4"), ("vy", "<f4"), ("vz", "<f4")])
ATT_DTYPE = np.dtype([("time_boot_ms", "<u4"), ("roll", "<f4"), ("pitch", "<f4"), ("yaw", "<f4"),
                      ("rollspeed", "<f4"), ("pitchspeed", "<f4"), ("yawspeed", "<f4")])
ALLY_DTYPE = np.dtype([("reward", "<f8"), ("tick", "<u4"), ("eo_rad", "<f4"), ("flags", "u1"), ("det_parts", "u1")])
ALLY_TICK_AT, ALLY_PARTS_AT = ALLY_DTYPE.fields["tick"][1], ALLY_DTYPE.fields["det_parts"][1]
# the per-tick messages, filed in bulk (``MavlinkLink._flush``), and where their tick is
HOT_IDS = np.array([ID_LPN, ID_ATTITUDE, ID_ALLY, ID_DET, ID_SENSOR], dtype=np.int64)
HOT_TICK_AT = np.array([0, 0, ALLY_TICK_AT, 0, 0], dtype=np.int64)  # LPN/ATT: time_boot_ms


class Status(NamedTuple):
    """CUAS_TRIAL_STATUS: the clock's report that closes a tick's batch."""

    request_id: int
    tick: int
    team_reward: float
    dt_s: float
    n_allies: int
    n_sensors: int
    neutralized: int
    allies_lost: int
    n_msgs: int
    outcome: int
    state: int
    session: int
    trial: int

    @property
    def key(self) -> tuple[int, int]:
        return self.session, self.trial


@dataclass(frozen=True)
class SwarmInfo:
    """What a swarm's clock announced of one trial (CUAS_SCENARIO)."""

    session: int
    trial: int
    seed: int
    scenario: Scenario
    digest: int
    n_allies: int
    n_sensors: int
    speedup: float  # 0: lockstep
    address: tuple | None  # the clock's

    @property
    def key(self) -> tuple[int, int]:
        return self.session, self.trial

    @property
    def realtime(self) -> bool:
        return self.speedup > 0

    def describe(self) -> str:
        clock = f"real time x{self.speedup:g}" if self.realtime else "lockstep"
        where = f" at {self.address[0]}:{self.address[1]}" if self.address else ""
        return (f"swarm{where}: {self.scenario.name}, seed {self.seed}, {_count(self.n_allies, 'ally', 'allies')}, "
                f"{_count(self.n_sensors, 'ground radar')}, {clock}")


def _count(n: int, one: str, many: str | None = None) -> str:
    return f"{n} {one if n == 1 else (many or one + 's')}"


class _Batch:
    __slots__ = ("lpn", "att", "ally", "sensor", "det", "count")

    def __init__(self) -> None:
        self.lpn: dict = {}
        self.att: dict = {}
        self.ally: dict = {}
        self.sensor: dict = {}
        self.det: dict = {}

    def size(self) -> int:
        return len(self.lpn) + len(self.att) + len(self.ally) + len(self.sensor) + len(self.det)


class MavlinkLink:
    """A ``Link`` over MAVLink 2 / UDP to a running ``cuas swarm``."""

    def __init__(
        self,
        scenario: Scenario | str | None = None,
        *,
        listen: tuple[str, int] = ("127.0.0.1", 14550),
        signing_key: bytes | None = None,
        realtime: bool = False,
        step_timeout_s: float = 0.25,
        retries: int = 40,
        connect_timeout_s: float = 10.0,
        quiet: bool = False,
        busy_poll_s: float = DEFAULT_BUDGET_S,
    ) -> None:
        # the scenario a reset asks for (a caller that owns the swarm); None: the swarm's own, learnt
        # from its announcement (``cuas gcs``)
        self.scenario_ref = "" if scenario is None else (scenario if isinstance(scenario, str) else scenario.name)
        self.scenario: Scenario | None = load_scenario(scenario) if isinstance(scenario, str) else scenario
        self.realtime = realtime
        self.step_timeout_s = step_timeout_s
        self.retries = retries
        self.connect_timeout_s = connect_timeout_s
        self.d = codec.dialect()
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        self.sock.bind(listen)
        self.sock.setblocking(False)
        self.address = self.sock.getsockname()
        # the clock's requests and replies use a socket of their own, so that waiting for a
        # tick wakes this process once (on the status that closes the batch), not per datagram
        self.ctrl = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.ctrl.bind((listen[0], 0))
        self.ctrl.setblocking(False)
        # lockstep: spin up to ``busy_poll_s`` before sleeping on the batch (``busypoll``); the
        # waits between a small batch's datagrams have their own average, as they are short
        self._busy = BusyPoll(0.0 if realtime else busy_poll_s)
        self._busy_burst = BusyPoll(0.0 if realtime else busy_poll_s)
        either = [self.ctrl, self.sock]
        self._either = lambda t: select.select(either, [], [], t)[0]
        self.mav = codec.make_mav(codec.GCS_SYSID, codec.GCS_COMPID, signing_key)
        # the per-tick messages stay payload bytes and are read in bulk with numpy (``_tick_data``)
        self.fr = codec.Framer(self.mav, raw_ids=(ID_SENSOR, ID_STATUS), payload_ids=(ID_ATTITUDE, ID_LPN, ID_ALLY, ID_DET))
        self.bulk_min = BULK_MIN
        self._plan_cache: dict = {}  # the commands' layout per set of vehicles (``_command_plan``)
        sp = self.fr.spec
        for mid, dt in ((ID_LPN, LPN_DTYPE), (ID_ATTITUDE, ATT_DTYPE), (ID_ALLY, ALLY_DTYPE)):
            assert sp(mid).size == dt.itemsize and sp(mid).struct.format.lstrip("<") == "".join(
                dt.fields[n][0].char for n in dt.names), mid
        self._det_part_at = codec.DET_DTYPE.fields["part"][1]  # CUAS_DETECTIONS stay payload bytes
        self._ix_status = tuple(sp(ID_STATUS).index(n) for n in Status._fields)
        self._hot_sizes = np.array([sp(int(m)).size for m in HOT_IDS], dtype=np.int64)
        if signing_key is None and not quiet:
            print("cuas gcs: MAVLink link is unauthenticated (no --signing-key)", file=sys.stderr)
        self.vehicles: dict[int, VehicleState] = {}
        self.counters: dict[str, int] = {}
        self._logged: set = set()
        self.request_id = 0
        self.tick: int | None = None
        self._last_status: TrialStatus | None = None  # of the latest tick given (``status``)
        self.n_allies = 0
        self.n_sensors = 0
        self.dt_s = self.scenario.params.dt_s if self.scenario is not None else 1.0
        self._batches: dict[int, _Batch] = {}
        # systems we accept: before the first reset every ally and sensor id, then the trial's
        self._max_ally, self._max_sensor = codec.MAX_ALLIES, codec.CLOCK_SYSID - 1
        self._status: dict[int, object] = {}  # request id -> last CUAS_TRIAL_STATUS
        self._rt_status: dict[int, object] = {}  # tick -> status (real time) of the trial in play
        self.trial_key: tuple[int, int] | None = None  # (session, trial) in play
        self._next: tuple[tuple[int, int], dict] | None = None  # a newer trial seen: its key, tick -> status
        self.announced: dict[tuple[int, int], SwarmInfo] = {}  # (session, trial) -> what the swarm said
        self._parts: dict[tuple, dict[int, str]] = {}  # announcements being assembled
        self._by_digest: dict[int, Scenario] = {}
        self.stale_statuses = 0  # statuses of an older trial, dropped
        self._adopt_after: int | None = None  # ``adopt`` entered a trial and waits for its first tick after this
        self._rt_arrived: dict[int, float] = {}  # real time: tick -> when its status came
        self._fill: dict[tuple[str, int], object] = {}  # each vehicle's last state messages of the trial in play
        self.patched_ticks = 0  # real-time ticks given with some vehicle's messages repeated
        self.signed_in = 0  # datagrams whose first packet was signed (for the error messages)
        self._acks: dict[tuple[int, int], int] = {}
        self._next_heartbeat = 0.0
        self._status_on_ctrl = False  # learnt from where the clock's replies arrive
        self._pending: list[tuple[bytes, tuple, bool]] = []  # received, not yet handled (``_flush``)
        self.messages_received = 0
        self.bytes_received = 0
        self.messages_sent = 0
        self.bytes_sent = 0
        self.datagrams_received = 0
        self.datagrams_sent = 0
        self.retransmits = 0

    # -- bookkeeping ------------------------------------------------------------------------

    def _bump(self, kind: str, detail: str = "") -> None:
        self.counters[kind] = self.counters.get(kind, 0) + 1
        if kind not in self._logged:
            self._logged.add(kind)
            print(f"cuas gcs: ignored {kind}{': ' + detail if detail else ''} (counted; logged once)", file=sys.stderr)

    def _claim(self, s: int, addr, now: float) -> bool:
        """May ``addr`` speak for system ``s``? Yes if it is the address ``s`` was heard from, or
        that address has been silent for ``LOST_AFTER_S`` (a restarted swarm takes over); no while
        another one still speaks for it (a second swarm sending to this port)."""
        v = self.vehicles.get(s)
        if v is None:
            v = self.vehicle(s)
        if v.addr == addr or v.addr is None or now - v.last_heard > LOST_AFTER_S:
            v.addr = addr
            v.last_heard = now
            return True
        self._bump("packets for a sysid that another address speaks for",
                   f"sysid {s} from {addr[0]}:{addr[1]}, while {v.addr[0]}:{v.addr[1]} spoke for it less than "
                   f"{LOST_AFTER_S:g} s ago (a second swarm sending to this port, or a restarted one: "
                   f"taken over once the first is silent for {LOST_AFTER_S:g} s)")
        return False

    def vehicle(self, sysid: int) -> VehicleState:
        v = self.vehicles.get(sysid)
        if v is None:
            v = self.vehicles[sysid] = VehicleState(sysid)
        return v

    def heartbeat_states(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """Allies 1..n, at one instant: link up (a heartbeat within ``LOST_AFTER_S``), and the
        seconds since their last heartbeat (inf for a system never heard)."""
        get = self.vehicles.get
        last = np.array([v.last_heartbeat if (v := get(s)) is not None else -np.inf for s in range(1, n + 1)])
        since = time.monotonic() - last
        return since < LOST_AFTER_S, since

    @property
    def status(self) -> TrialStatus | None:
        """The trial status of the latest tick the link gave (None before the first)."""
        return self._last_status

    def tap(self, wrap) -> list:
        """Put ``wrap(sock)`` in place of the data socket and the clock's (a tlog of every packet,
        the station's latency probe); returns the two wrappers, the data socket's first."""
        self.sock, self.ctrl = wrap(self.sock), wrap(self.ctrl)
        return [self.sock, self.ctrl]

    def allies_online(self) -> list[int]:
        return sorted(s for s, v in self.vehicles.items() if 1 <= s <= codec.MAX_ALLIES and v.link_up)

    # -- receiving ----------------------------------------------------------------------------

    def pump(self, timeout_s: float = 0.0) -> int:
        """Receive and handle everything that arrives within ``timeout_s``; returns datagrams read."""
        deadline = time.monotonic() + timeout_s
        self._heartbeat()
        while True:
            n = self._read_sock()
            if n or self._pending:
                self._flush()
            if n:
                return n  # drained what had arrived
            left = deadline - time.monotonic()
            if left <= 0:
                return n
            select.select([self.sock], [], [], min(left, 0.5))
            self._heartbeat()

    def _wait_ctrl(self, timeout_s: float) -> None:
        """Wait for the clock's reply on the control socket and queue it (the next ``pump``
        handles it with the rest of the batch).

        Direct link: the batch's datagrams reach the main socket before the status that closes
        it. The first of them wakes us; from then on the main socket is read every
        ``BURST_POLL_S`` (a sleep on the control socket alone, so the datagrams do not wake us
        one by one) and what was read is handled in bulk once ``bulk_min`` datagrams wait,
        while the swarm is still sending the rest: when the status comes, most of the batch is
        filed. A batch of fewer datagrams than ``bulk_min`` (a small swarm) is handled datagram by
        datagram as it arrives instead, each wakes us: the swarm is still sending the rest, so by
        the time the status comes the batch is filed but for its last datagrams. Through a proxy
        the status may come to the main socket: then both are watched."""
        deadline = time.monotonic() + timeout_s
        ctrl, sock = self.ctrl, self.sock
        burst = False
        small = self.n_allies + self.n_sensors + 1 < self.bulk_min
        while True:
            try:
                data, addr = ctrl.recvfrom(65536)
                break
            except BlockingIOError:
                pass
            left = deadline - time.monotonic()
            if left <= 0:
                return
            if not self._status_on_ctrl:
                r, _, _ = select.select([ctrl, sock], [], [], left)
                if ctrl not in r:
                    return
                continue
            if not burst:
                r = self._busy.wait(self._either, left)
                if not r:
                    return
                burst = sock in r
                continue
            self._read_sock()
            if small:
                self._flush()
                self._busy_burst.wait(self._either, left)
                continue
            if len(self._pending) >= self.bulk_min:
                self._flush()  # then straight on: more will have come meanwhile
                continue
            select.select([ctrl], [], [], min(left, BURST_POLL_S))
        self._datagram(data, addr, clock=True)
        while True:
            try:
                data, addr = ctrl.recvfrom(65536)
            except BlockingIOError:
                break
            self._datagram(data, addr, clock=True)

    def _read_sock(self) -> int:
        """Queue every datagram waiting at the main socket (through ``_datagram``, where every
        received datagram goes); returns how many."""
        recv, queue = self.sock.recvfrom, self._datagram
        n = 0
        while True:
            try:
                data, addr = recv(65536)
            except BlockingIOError:
                return n
            queue(data, addr)
            n += 1

    def _datagram(self, data: bytes, addr, clock: bool = False) -> None:
        """A received datagram: queued, handled with the others of its burst by ``_flush``."""
        self._pending.append((data, addr, clock))
        if len(data) > 2 and data[2] & 1:
            self.signed_in += 1

    def _flush(self) -> None:
        """Handle the queued datagrams. A burst of ``bulk_min`` or more (a lockstep tick of a
        large swarm): all their packets found and checked in one compiled call
        (``kernels.scan_datagrams``, the rules of ``Framer.parse``), the per-tick messages filed
        in bulk, everything else one by one (``_handle``). A smaller one datagram by datagram
        (``_datagram_one``). Both leave the same state (``tests/gcs/test_link_receive.py``)."""
        pend = self._pending
        if not pend:
            return
        self._pending = []
        self.datagrams_received += len(pend)
        if len(pend) < self.bulk_min:  # a small burst costs less datagram by datagram
            for data, addr, clock in pend:
                self.bytes_received += len(data)
                self._datagram_one(data, addr, clock)
            return
        burst = codec.scan_burst([p[0] for p in pend], [self.fr] * len(pend))
        blob, buf, start, plen, msgid, sysid, compid, signed, dgram, bad, ok = burst
        self.bytes_received += len(blob)
        k = codec.framing_kernels()
        for d in np.flatnonzero(bad).tolist():
            addr = pend[d][1]
            self._bump("malformed or badly signed packet", f"from {addr[0]}:{addr[1]}")
        s = sysid
        known = self._known(s)
        # each system's packets must come from the address that speaks for it (``_claim``): one
        # claim per datagram and system, in arrival order; off the clock's socket only (replies to us)
        clock = [p[2] for p in pend]  # per datagram: came on the clock's socket
        off_clock = ~np.array(clock, dtype=bool)[dgram]  # per packet
        okd = np.flatnonzero(ok & known & off_clock)
        foreign = None  # per packet: from an address that may not speak for its system
        if okd.size:
            pair = dgram * 256 + sysid
            keys, at = np.unique(pair[okd], return_index=True)
            now = time.monotonic()
            refused = [kk for kk in keys[np.argsort(at)].tolist() if not self._claim(kk & 255, pend[kk >> 8][1], now)]
            if refused:
                foreign = np.isin(pair, refused)
                known = known & ~foreign
        tm = self.dt_s * 1000.0  # LPN and ATTITUDE carry their tick as time_boot_ms
        hot = codec.HotMessages(HOT_IDS, self._hot_sizes, HOT_TICK_AT, np.array([tm, tm, 0.0, 0.0, 0.0]))
        kind, order, hb, rows, row_at, tick = k.sort_burst(burst, known, hot)
        n_ok = int(ok.sum())
        if n_ok == len(kind) and not (~known).any() and hb[-1] == len(kind):  # the common burst: all good, all hot
            other = ()
        else:
            for j in np.flatnonzero(kind == -2).tolist():
                if foreign is None or not foreign[j]:  # those were counted by _claim
                    self._unknown(int(sysid[j]))
            other = np.flatnonzero(kind == len(HOT_IDS)).tolist()
        # the sender of each system: its component and (off the clock's socket) its address
        # (the last packet of each system gives both; systems in the order they first appear)
        sys_l, last, last_off = k.senders(s, kind >= 0, off_clock)
        vehicles = self.vehicles
        for sy, co, d in zip(sys_l.tolist(), compid[last].tolist(), np.where(last_off >= 0, dgram[last_off], -1).tolist()):
            v = vehicles.get(sy) or self.vehicle(sy)
            v.compid = co
            if d >= 0:
                v.addr = pend[d][1]
        hbl, ral = hb.tolist(), row_at.tolist()
        for h, mid in enumerate(HOT_IDS.tolist()):
            lo, hi = hbl[h], hbl[h + 1]
            if hi > lo:
                sel = order[lo:hi]
                size = int(self._hot_sizes[h])
                self._file(mid, rows[ral[h] : ral[h + 1]].reshape(hi - lo, size), s[sel].tolist(), tick[sel].tolist())
        decode_failed = 0
        for j in other:
            mid, sy, p = int(msgid[j]), int(sysid[j]), int(plen[j])
            value = self.fr.value_at(blob, int(start[j]), mid, p, 12 + p + (13 if signed[j] else 0))
            if value is None:
                decode_failed += 1
                addr = pend[int(dgram[j])][1]
                self._bump("malformed or badly signed packet", f"from {addr[0]}:{addr[1]}")
                continue
            self._handle(mid, sy, value, clock[int(dgram[j])])
        self.messages_received += n_ok - decode_failed

    def _datagram_one(self, data: bytes, addr, clock: bool) -> None:
        items, bad = self.fr.parse(data)
        if bad:
            self._bump("malformed or badly signed packet", f"from {addr[0]}:{addr[1]}")
        self.messages_received += len(items)
        last_s = v = None  # a datagram's packets come from one system: looked up once
        last_t = b_t = None  # and mostly of one tick: its batch looked up once
        refused = ()  # systems this address may not speak for (``_claim``, once per datagram and system)
        for mid, s, comp, m in items:
            if s != last_s:
                if not self._known(s):
                    self._unknown(s)
                    continue
                if s in refused:
                    continue
                if not clock and not self._claim(s, addr, time.monotonic()):
                    refused = (*refused, s)
                    continue
                v = self.vehicles.get(s)
                if v is None:
                    v = self.vehicle(s)
                last_s = s
            v.compid = comp
            if mid == ID_LPN or mid == ID_ATTITUDE:  # payload bytes: time_boot_ms first
                t = int(round(int.from_bytes(m[:4], "little") / (self.dt_s * 1000.0)))
                if t != last_t:
                    b_t, last_t = self._batch(t), t
                b = b_t
                if mid == ID_LPN:
                    b.lpn[s] = m
                    v.last["LOCAL_POSITION_NED"] = m
                else:
                    b.att[s] = m
                    v.last["ATTITUDE"] = m
            elif mid == ID_DET or mid == ID_ALLY or mid == ID_SENSOR:
                at = ALLY_TICK_AT if mid == ID_ALLY else 0
                t = m[0] if mid == ID_SENSOR else int.from_bytes(m[at : at + 4], "little")
                if t != last_t:
                    b_t, last_t = self._batch(t), t
                b = b_t
                if mid == ID_DET:
                    b.det[(s, m[self._det_part_at])] = m
                elif mid == ID_ALLY:
                    b.ally[s] = m
                else:
                    b.sensor[s] = m
            else:
                self._handle(mid, s, m, clock)

    def _file(self, mid: int, rows: np.ndarray, keys: list, ticks: list) -> None:
        """Per-tick messages (payload rows of one message id from systems ``keys``, in arrival
        order) into the batches of their ticks; a repeated message replaces the earlier one."""
        n, size = rows.shape
        if mid == ID_SENSOR:
            values = rows.reshape(-1).view(self.fr.spec(mid).dtype).tolist()  # wire-order tuples
        else:
            blob = rows.tobytes()
            values = [blob[q : q + size] for q in range(0, n * size, size)]
        if mid == ID_DET:
            keys = list(zip(keys, rows[:, self._det_part_at].tolist()))
        elif mid == ID_LPN or mid == ID_ATTITUDE:
            name = "LOCAL_POSITION_NED" if mid == ID_LPN else "ATTITUDE"
            vehicles = self.vehicles
            for sy, val in dict(zip(keys, values)).items():
                vehicles[sy].last[name] = val
        t = ticks[0]
        one_tick = ticks.count(t) == n
        for t in ([t] if one_tick else sorted(set(ticks))):
            b = self._batch(t)
            slot = {ID_LPN: b.lpn, ID_ATTITUDE: b.att, ID_ALLY: b.ally, ID_DET: b.det, ID_SENSOR: b.sensor}[mid]
            if one_tick:
                slot.update(zip(keys, values))
            else:
                slot.update((key, val) for key, val, x in zip(keys, values, ticks) if x == t)

    def _unknown(self, s: int) -> None:
        g = self._max_sensor - codec.SENSOR_SYSID_BASE
        self._bump("packet from an unknown system",
                   f"sysid {s}; the trial's are allies 1..{self._max_ally}"
                   + (f", ground radars {codec.SENSOR_SYSID_BASE + 1}..{self._max_sensor}" if g > 0 else "")
                   + f" and the clock {codec.CLOCK_SYSID}")

    def _known(self, s):
        """Is ``s`` (a sysid, or an array of them) a system of the trial: an ally, a ground
        sensor or the clock? Before the first trial every ally and sensor id is."""
        return (s <= self._max_ally) | (s == codec.CLOCK_SYSID) | ((s > codec.SENSOR_SYSID_BASE) & (s <= self._max_sensor))

    def _batch(self, tick: int) -> _Batch:
        b = self._batches.get(tick)
        if b is None:
            b = self._batches[tick] = _Batch()
        return b

    def _handle(self, mid: int, s: int, m, clock: bool) -> None:
        """One message that is not a per-tick one (its sender is already noted by ``_flush``)."""
        v = self.vehicles.get(s)
        if v is None:
            v = self.vehicle(s)
        if mid == ID_STATUS:
            st = Status(*[m[k] for k in self._ix_status])
            if st.request_id:  # a reply to one of our requests
                self._status_on_ctrl = clock
                self._status[st.request_id] = st
            elif st.key == self.trial_key:  # a tick the swarm made by itself (real time)
                self._rt_status[st.tick] = st
                self._rt_arrived[st.tick] = time.monotonic()
                if len(self._rt_arrived) > 64:
                    for t in [t for t in self._rt_arrived if t not in self._rt_status]:
                        del self._rt_arrived[t]
            elif self._newer(st.key):  # a new swarm's first batch, or a trial someone else started
                if self._next is None or self._next[0] != st.key:
                    self._next = (st.key, {})
                ticks = self._next[1]
                ticks[st.tick] = st
                for t in [t for t in ticks if t < st.tick - 4]:
                    del ticks[t]
            else:
                self.stale_statuses += 1
        elif mid == ID_SCENARIO:
            self._announcement(m, v.addr)
        elif mid == ID_HEARTBEAT:
            v.last_heartbeat = time.monotonic()
            v.mav_type, v.autopilot = m.type, m.autopilot
            v.mode, v.system_status = m.custom_mode, m.system_status
            v.armed = bool(m.base_mode & 128)
        elif mid == ID_ACK:
            self._acks[(s, m.command)] = m.result
        elif mid == ID_PARAM_VALUE:
            pid = m.param_id.decode() if isinstance(m.param_id, bytes) else m.param_id
            v.params[pid.rstrip("\x00")] = m.param_value
        else:
            v.last[m.msgname] = m

    def _newer(self, key: tuple[int, int]) -> bool:
        """Is ``key`` a trial after the one in play (another swarm, or a later trial of this one)?"""
        cur = self.trial_key
        return cur is None or key[0] != cur[0] or key[1] > cur[1]

    def _announcement(self, m, addr) -> None:
        """One part of a CUAS_SCENARIO announcement; the whole, once every part is in."""
        key, digest = (int(m.session), int(m.trial)), int(m.digest)
        known = self.announced.get(key)
        if known is None or known.digest != digest:
            parts = self._parts.setdefault((key, digest), {})
            text = m.text.decode("ascii", "replace") if isinstance(m.text, bytes) else str(m.text)
            parts[int(m.part)] = text.rstrip("\x00")
            if len(parts) < m.parts or any(k not in parts for k in range(m.parts)):
                while len(self._parts) > 2 * KEEP_ANNOUNCED:  # parts of announcements never completed
                    del self._parts[next(iter(self._parts))]
                return
            del self._parts[(key, digest)]
            text = "".join(parts[k] for k in range(m.parts))
            if zlib.crc32(text.encode("ascii", "replace")) != digest:
                self._bump("scenario announcement that fails its check", f"session {key[0]} trial {key[1]}")
                return
            scenario = self._by_digest.get(digest)
            if scenario is None:
                try:
                    scenario = scenario_from_text(text, "the swarm's scenario")
                except ConfigError as exc:
                    self._bump("scenario announcement that is not a valid scenario", str(exc))
                    return
                self._by_digest[digest] = scenario
            self.announced[key] = SwarmInfo(session=key[0], trial=key[1], seed=int(m.seed), scenario=scenario,
                                            digest=digest, n_allies=int(m.n_allies), n_sensors=int(m.n_sensors),
                                            speedup=float(m.speedup), address=addr)
            while len(self.announced) > KEEP_ANNOUNCED:
                del self.announced[next(iter(self.announced))]
        if self.trial_key is not None and self._newer(key) and (self._next is None or self._next[0] != key):
            self._next = (key, {})  # a restarted swarm announces itself before its first tick reaches us

    @property
    def swarm(self) -> SwarmInfo | None:
        """What the swarm announced of the trial in play (before any: the latest announcement)."""
        if self.trial_key is not None and self.trial_key in self.announced:
            return self.announced[self.trial_key]
        clock = self.vehicles.get(codec.CLOCK_SYSID)
        same = [i for i in self.announced.values() if clock is not None and i.address == clock.addr]
        if same or self.trial_key is not None:  # never another swarm's announcement for the trial in play
            return same[-1] if same else None
        return list(self.announced.values())[-1] if self.announced else None

    def _change_error(self) -> TrialChanged:
        key = self._next[0] if self._next else None
        info = self.announced.get(key) if key else None
        if key is not None and self.trial_key is not None and key[0] == self.trial_key[0]:
            what = "the swarm started another trial" + (f" ({info.scenario.name}, seed {info.seed})" if info else "")
            return TrialChanged(what + "; someone else reset it?")
        clock = self.vehicles.get(codec.CLOCK_SYSID)
        where = f" ({info.describe()})" if info else (f" (at {clock.addr[0]}:{clock.addr[1]})" if clock and clock.addr else "")
        return TrialChanged(f"another swarm answers the clock now{where}: the swarm was restarted?")

    # -- sending ------------------------------------------------------------------------------

    def _send(self, addr, msgs: list, sock: socket.socket | None = None) -> None:
        sock = sock or self.sock
        buf = b""
        fr = self.fr
        for m in msgs:
            p = fr.encode(m[0], *m[1]) if type(m) is tuple else fr.pack(m)
            if buf and len(buf) + len(p) > MAX_DATAGRAM:
                self._sendto(sock, buf, addr)
                buf = b""
            buf += p
        if buf:
            self._sendto(sock, buf, addr)
        self.messages_sent += len(msgs)

    def _sendto(self, sock: socket.socket, data, addr) -> None:
        """Every datagram the link sends goes through here."""
        sock.sendto(data, addr)
        self.bytes_sent += len(data)
        self.datagrams_sent += 1

    def _heartbeat(self) -> None:
        now = time.monotonic()
        if now < self._next_heartbeat:
            return
        self._next_heartbeat = now + 1.0
        d = self.d
        hb = d.MAVLink_heartbeat_message(d.MAV_TYPE_GCS, d.MAV_AUTOPILOT_INVALID, 0, 0, d.MAV_STATE_ACTIVE, 3)
        for v in list(self.vehicles.values()):
            if v.addr is not None and v.link_up:
                self._send(v.addr, [hb])

    def command_long(self, sysid: int, command: int, params=(0, 0, 0, 0, 0, 0, 0), *, timeout_s: float = 0.5,
                     retries: int = 3, component: int = codec.AUTOPILOT_COMPID) -> int | None:
        """Send a COMMAND_LONG and wait for its ACK (bounded retries); the MAV_RESULT or None."""
        v = self.vehicles.get(sysid)
        if v is None or v.addr is None:
            raise LinkError(f"no vehicle with sysid {sysid}")
        p = list(params) + [0.0] * (7 - len(params))
        for attempt in range(retries + 1):
            self._acks.pop((sysid, command), None)
            msg = self.d.MAVLink_command_long_message(sysid, component, command, attempt, *p)
            self._send(v.addr, [msg])
            deadline = time.monotonic() + timeout_s
            while time.monotonic() < deadline:
                self.pump(min(0.02, deadline - time.monotonic()))
                if (sysid, command) in self._acks:
                    return self._acks.pop((sysid, command))
        return None

    # -- the clock ----------------------------------------------------------------------------

    def wait_for_clock(self, timeout_s: float | None = None) -> None:
        """Wait until the swarm's clock has been heard (bounded: ``connect_timeout_s``)."""
        limit = self.connect_timeout_s if timeout_s is None else timeout_s
        deadline = time.monotonic() + limit
        while codec.CLOCK_SYSID not in self.vehicles or self.vehicles[codec.CLOCK_SYSID].addr is None:
            if time.monotonic() >= deadline:
                raise LinkError(f"no swarm heard on {self.address[0]}:{self.address[1]} within {limit:g} s "
                                f"(is `cuas swarm` running with --gcs {self.address[0]}:{self.address[1]}?)"
                                + self._signing_hint())
            self.pump(0.05)

    def wait_for_swarm(self, timeout_s: float | None = None) -> SwarmInfo:
        """Wait until the swarm's clock has been heard and has announced what it runs; returns that."""
        limit = self.connect_timeout_s if timeout_s is None else timeout_s
        deadline = time.monotonic() + limit
        self.wait_for_clock(limit)
        while True:
            info = self.swarm
            if info is not None and info.address == self.vehicles[codec.CLOCK_SYSID].addr:
                return info
            if time.monotonic() >= deadline:
                a = self.vehicles[codec.CLOCK_SYSID].addr
                raise LinkError(f"the swarm's clock at {a[0]}:{a[1]} announced no scenario (CUAS_SCENARIO) within "
                                f"{limit:g} s: is it a `cuas swarm` of this version?")
            self.pump(0.05)

    def _signing_hint(self) -> str:
        """What the failure messages add when the packets' signing is a likely cause."""
        if self.fr.rejected:
            return (f"; {self.fr.rejected} packets were rejected as unsigned or wrongly signed: "
                    "does --signing-key name the swarm's key?")
        if self.signed_in and self.mav.signing.secret_key is None:
            return "; the swarm signs its packets and rejects unsigned commands: give the GCS its --signing-key"
        return ""

    def _clock(self, op: int, *, seed: int | None = None, tick: int = 0, n_commands: int = 0, scenario: str = "") -> tuple:
        """A CUAS_CLOCK request as ``(msgid, field values in declaration order)``, which ``_send``
        frames directly (``Framer.encode``: the bytes pymavlink's message would pack to)."""
        return (54005, (0 if seed is None else int(seed) & 0xFFFFFFFFFFFFFFFF, self.request_id, tick, n_commands,
                        codec.CLOCK_SYSID, codec.CLOCK_COMPID, op, int(seed is not None), scenario.encode()[:64]))

    def _exchange(self, sends: list, tick_expected: int | None, commands: tuple | None = None,
                  watch: bool = True) -> tuple:
        """Send (the ``commands`` plan, then ``sends``, the last of them to the clock), wait for the
        status of ``self.request_id`` and its full batch; retry on loss. ``watch``: a newer trial
        on the link ends the wait (``TrialChanged``)."""
        rid = self.request_id
        got_at = 0.0  # when the reply came
        for attempt in range(self.retries + 1):
            if attempt:
                self.retransmits += 1
            if commands is not None:
                self._send_commands(commands)
            for addr, msgs in sends[:-1]:
                self._send(addr, msgs)
            self._send(sends[-1][0], sends[-1][1], sock=self.ctrl)
            deadline = time.monotonic() + self.step_timeout_s
            while True:
                st = self._status.get(rid)
                if st is not None:
                    if st.state == 1:  # INCOMPLETE: commands lost, resend them
                        del self._status[rid]
                        break
                    if st.state in (2, 3):
                        raise LinkError(f"swarm refused request {rid} (state {st.state}, tick {st.tick})")
                    b = self._batches.get(st.tick)
                    if (b.size() if b else 0) >= st.n_msgs and self._batch_complete(st, b):
                        del self._status[rid]
                        return st, b
                    got_at = got_at or time.monotonic()
                    if st.state == STATE_REALTIME and time.monotonic() - got_at >= self._grace_s():
                        del self._status[rid]  # a real-time reset: its first tick goes as the others (``wait_tick``)
                        return st, b
                elif watch and self._next is not None:
                    raise self._change_error()
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                if st is None:
                    self._wait_ctrl(min(left, 0.05))
                    self.pump(0.0)
                else:  # status here, batch not yet: give stragglers a moment
                    self.pump(min(left, 0.01))
            if st is not None and st.state == 0:
                sends, commands = sends[-1:], None  # the batch was incomplete: the repeated request gets it again
        raise LinkError(f"swarm not answering request {rid} after {self.retries} retries" + self._signing_hint())

    def _batch_complete(self, st, b) -> bool:
        if b is None:
            return st.n_allies == 0 and st.n_sensors == 0
        n, g = st.n_allies, st.n_sensors
        if len(b.ally) < n or len(b.lpn) < n or len(b.att) < n or len(b.sensor) < g:
            return False
        ip = ALLY_PARTS_AT
        for s in range(1, n + 1):
            a = b.ally.get(s)
            if a is None or s not in b.lpn or s not in b.att:
                return False
            for p in range(a[ip]):
                if (s, p) not in b.det:
                    return False
        for k in range(g):
            s = codec.SENSOR_SYSID_BASE + 1 + k
            ss = b.sensor.get(s)
            if ss is None:
                return False
            for p in range(ss[5]):
                if (s, p) not in b.det:
                    return False
        return True

    def _tick_data(self, st, b: _Batch) -> TickData:
        n, g = st.n_allies, st.n_sensors
        self.n_allies, self.n_sensors = n, g
        self._max_ally, self._max_sensor = n, codec.SENSOR_SYSID_BASE + g
        self.dt_s = st.dt_s
        self.tick = st.tick
        allies = range(1, n + 1)
        lpn, att, ally = b.lpn, b.att, b.ally
        lp = np.frombuffer(b"".join([lpn[s] for s in allies]), dtype=LPN_DTYPE)
        at = np.frombuffer(b"".join([att[s] for s in allies]), dtype=ATT_DTYPE)
        al = np.frombuffer(b"".join([ally[s] for s in allies]), dtype=ALLY_DTYPE)
        radars = range(codec.SENSOR_SYSID_BASE + 1, codec.SENSOR_SYSID_BASE + 1 + g)
        sens = [b.sensor[s] for s in radars]
        gr_pos = np.array([[m[1], m[2]] for m in sens], dtype=np.float64).reshape(-1, 2)
        gr_active = np.array([bool(m[4]) for m in sens], dtype=bool)
        parts = [m[5] for m in sens] + al["det_parts"].tolist()
        det_msgs = b.det
        payloads = [det_msgs[(s, p)] for s, c in zip((*radars, *allies), parts) for p in range(c)]
        rec = np.frombuffer(b"".join(payloads), dtype=codec.DET_DTYPE)
        res_mm = int(rec["res_mm"][0]) if payloads else 100
        link_up, since = self.heartbeat_states(n)
        for t in [t for t in self._batches if t <= st.tick]:
            del self._batches[t]
        # tick_data_from_wire's values in one compiled pass (kernels.wire_view; the same bits,
        # tests/gcs/test_link_receive.py), but for detections out of slot order (a third party's)
        ok, pos, vel, heading, eo, state, spos, lens, codes, fpos, payload, owner, ally_i, slot = codec.framing_kernels().wire_view(
            codec.AllyFields(lp["x"], lp["y"], lp["vx"], lp["vy"], at["yaw"], al["eo_rad"], al["flags"]), gr_pos, gr_active,
            rec, np.asarray(parts, dtype=np.int64), res_mm, codec.ViewCodes(STATUS_BITS, SLOT_BITS, SLOT_CODES, GR_CODE))
        if ok:
            data = assemble_tick(st.tick, st.tick * st.dt_s, g, pos, vel, heading, eo, state, spos, lens, codes, fpos,
                                 payload, owner, ally_i, slot, al["reward"].astype(np.float64), codec.OUTCOME_NAMES.get(st.outcome),
                                 st.team_reward, st.neutralized, st.allies_lost, link_up, since)
        else:
            data = self._tick_data_from_wire(st, lp, at, al, sens, gr_pos, gr_active, payloads, parts, link_up, since)
        self._last_status = data.status
        return data

    def _tick_data_from_wire(self, st, lp, at, al, sens, gr_pos, gr_active, payloads, parts, link_up, since) -> TickData:
        """``_tick_data`` through ``tick_data_from_wire`` (detections out of slot order)."""
        n, g = st.n_allies, st.n_sensors
        f64 = np.float64
        aw = codec.AllyWire(
            north_m=lp["x"].astype(f64), east_m=lp["y"].astype(f64), vn_m_s=lp["vx"].astype(f64),
            ve_m_s=lp["vy"].astype(f64), yaw_rad=at["yaw"].astype(f64), eo_rad=al["eo_rad"].astype(f64),
            reward=al["reward"].astype(f64), flags=al["flags"].copy(),
        )
        res_mm, offsets, info, counts = codec.detections_from_payloads(payloads, parts)
        det = codec.DetWire(
            res_mm=res_mm,
            endpoint=np.repeat(np.arange(g + n), counts),
            offsets=offsets.reshape(-1, 2),
            info=info,
            bounds=np.concatenate(([0], np.cumsum(counts))).astype(np.int64),
        )
        return tick_data_from_wire(
            st.tick, st.dt_s, aw, gr_pos, gr_active, det, codec.OUTCOME_NAMES.get(st.outcome), st.team_reward,
            st.neutralized, st.allies_lost, link_up, since)

    def reset(self, seed: int | None) -> TickData:
        """Start a new trial with ``seed`` (None: the swarm draws one), of the link's scenario if it
        was made with one, else of the swarm's own; returns tick 1's data. Whether the swarm runs
        lockstep or real time is read from its reply (``realtime``)."""
        if self.scenario is None:
            self.wait_for_swarm()
        else:
            self.wait_for_clock()
        self.request_id += 1
        self.pump(0.0)  # what has come is of the trial before: filed now, then dropped with it
        self._batches.clear()
        self._rt_status.clear()
        self._next = None  # this reset starts the trial to play
        # the new trial may have more allies than the last: accept every id until its status
        self._max_ally, self._max_sensor = codec.MAX_ALLIES, codec.CLOCK_SYSID - 1
        clock = self.vehicles[codec.CLOCK_SYSID].addr
        msg = self._clock(1, seed=seed, scenario=self.scenario_ref)
        st, b = self._exchange([(clock, [msg])], None, watch=False)
        self._enter(st.key, {t: x for t, x in self._next[1].items() if t > st.tick}
                    if self._next is not None and self._next[0] == st.key else {}, keep=(st.tick,))
        self.realtime = st.state == STATE_REALTIME
        if self.realtime and not self._batch_complete(st, b):  # datagrams lost: as any real-time tick
            self._rt_status[st.tick] = st
            self._rt_arrived[st.tick] = 0.0
            return self.wait_tick(after=st.tick - 1)
        if self.realtime:
            self._keep_fill(st, b)
        return self._tick_data(st, b)

    def adopt(self, timeout_s: float | None = None) -> TickData:
        """Real time: take over the newer trial on the link (after ``TrialChanged``) from its first
        complete tick, without resetting it."""
        if self._next is not None:
            key, ticks = self._next
            first = min(ticks) if ticks else 0
            self._enter(key, dict(ticks), keep=range(first, first + 3) if ticks else ())
            # its vehicles may be more than the last trial's: accept every id until its first tick
            self._max_ally, self._max_sensor = codec.MAX_ALLIES, codec.CLOCK_SYSID - 1
            self.realtime = True
            self.tick = None
            self._adopt_after = first - 1
        elif self._adopt_after is None:
            raise LinkError("no other trial on the link to take over")
        tick = self.wait_tick(after=self._adopt_after, timeout_s=timeout_s)  # a timeout: call again
        self._adopt_after = None
        deadline = time.monotonic() + 2.5  # its announcement (once a second): the trial's scenario and seed
        while self.trial_key not in self.announced and time.monotonic() < deadline:
            self.pump(0.05)
        info = self.announced.get(self.trial_key)
        if info is not None:
            self.scenario = info.scenario
        return tick

    def _enter(self, key: tuple[int, int], ticks: dict, keep) -> None:
        """Play trial ``key`` from now: its scenario (if announced), its real-time statuses so far;
        the batches of other ticks than ``keep`` belong to another trial and go."""
        self.trial_key = key
        self._next = None
        self._rt_status = ticks
        self._fill = {}
        now = time.monotonic()
        self._rt_arrived = {t: now for t in ticks}
        keep = set(keep)
        for t in [t for t in self._batches if t not in keep and t not in ticks]:
            del self._batches[t]
        info = self.announced.get(key)
        if info is not None:
            self.scenario = info.scenario
        elif self.scenario is None and self.swarm is not None:
            self.scenario = self.swarm.scenario

    def step(self, commands: AllyActions) -> TickData:
        """Send this tick's commands; lockstep: advance one tick; real time: the next tick
        (``send`` then ``wait_tick``)."""
        if self.tick is None:
            raise LinkError("MavlinkLink.step before reset")
        if self.realtime:
            return self.wait_tick(after=self.send(commands))
        k = self.tick
        plan = self._plan_commands(commands)
        self.request_id += 1
        clock = self.vehicles[codec.CLOCK_SYSID].addr
        st, b = self._exchange([(clock, [self._clock(0, tick=k, n_commands=len(plan[0]))])], k + 1, plan)
        return self._tick_data(st, b)

    def send(self, commands: AllyActions) -> int:
        """Real time: send this tick's commands at once; returns the tick they answer (the next one
        comes from ``wait_tick(after=it)``, meanwhile the caller does its bookkeeping)."""
        if self.tick is None:
            raise LinkError("MavlinkLink.send before reset")
        if not self.realtime:
            raise LinkError("MavlinkLink.send: the swarm runs lockstep (step sends and advances)")
        self._send_commands(self._plan_commands(commands))
        return self.tick

    def _plan_commands(self, commands: AllyActions) -> tuple:
        """The tick's commands for every vehicle heard (``_command_plan``)."""
        k = self.tick
        p = self.scenario.params
        w = codec.command_wire(commands, p.v_sr_max_m_s, p.v_as_max_rad_s)
        # every vehicle's commands, framed in one call: per ally SET_POSITION_TARGET_LOCAL_NED and
        # CUAS_ALLY_COMMAND, per radar CUAS_SENSOR_COMMAND, each vehicle's in one datagram
        addrs, ix, gx = [], [], []
        for i in range(min(self.n_allies, len(w["vn"]))):
            v = self.vehicles.get(i + 1)
            if v is not None and v.addr is not None:
                addrs.append(v.addr)
                ix.append(i)
        for g in range(min(self.n_sensors, len(w["gr_rate"]))):
            v = self.vehicles.get(codec.SENSOR_SYSID_BASE + 1 + g)
            if v is not None and v.addr is not None:
                addrs.append(v.addr)
                gx.append(g)
        return self._command_plan(k, w, np.array(ix, dtype=np.int64), np.array(gx, dtype=np.int64), addrs)

    def _command_plan(self, k: int, w: dict, ix: np.ndarray, gx: np.ndarray, addrs: list) -> tuple:
        """The tick's commands as payloads in one buffer, laid out for ``codec.frame_batch``:
        per ally (``ix``) SET_POSITION_TARGET_LOCAL_NED then CUAS_ALLY_COMMAND, per radar (``gx``)
        CUAS_SENSOR_COMMAND; the layout and the constant fields are kept while the vehicles do
        not change, only this tick's values are written."""
        key = (ix.tobytes(), gx.tobytes())
        lay = self._plan_cache.get(key)
        if lay is None:
            lay = self._plan_cache[key] = self._plan_layout(ix, gx)
        sp, ac, sc, payload, pstart, psize, msgid, group = lay
        sp["time_boot_ms"] = codec.tick_ms(k, self.dt_s)
        sp["vx"], sp["vy"], sp["yaw_rate"] = w["vn"][ix], w["ve"][ix], w["yaw_rate"][ix]
        ac["tick"] = k
        ac["eo_rate"], ac["flags"] = w["eo_rate"][ix], w["flags"][ix]
        if gx.size:
            sc["tick"] = k
            sc["rate"] = w["gr_rate"][gx]
        return addrs, msgid, payload, pstart, psize, group

    def _plan_layout(self, ix: np.ndarray, gx: np.ndarray) -> tuple:
        fr = self.fr
        n, g = ix.shape[0], gx.shape[0]
        d84, d03, d04 = fr.spec(84).dtype, fr.spec(54003).dtype, fr.spec(54004).dtype
        z84, z03, z04 = d84.itemsize, d03.itemsize, d04.itemsize
        payload = np.zeros(n * (z84 + z03) + g * z04, dtype=np.uint8)
        sp = payload[: n * z84].view(d84)
        ac = payload[n * z84 : n * (z84 + z03)].view(d03)
        sc = payload[n * (z84 + z03) :].view(d04)
        sp["target_system"], sp["target_component"] = ix + 1, codec.AUTOPILOT_COMPID
        sp["coordinate_frame"], sp["type_mask"] = 1, TYPE_MASK_VELOCITY
        ac["target_system"], ac["target_component"] = ix + 1, codec.AUTOPILOT_COMPID
        sc["target_system"], sc["target_component"] = codec.SENSOR_SYSID_BASE + 1 + gx, codec.PERIPHERAL_COMPID
        r = np.arange(n)
        pstart = np.concatenate((np.stack((r * z84, n * z84 + r * z03), axis=1).reshape(-1),
                                 n * (z84 + z03) + np.arange(g) * z04)).astype(np.int64)
        psize = np.concatenate((np.tile([z84, z03], n), np.full(g, z04))).astype(np.int64)
        msgid = np.concatenate((np.tile([84, 54003], n), np.full(g, 54004))).astype(np.int64)
        group = np.concatenate((np.repeat(r, 2), n + np.arange(g))).astype(np.int64)
        return sp, ac, sc, payload, pstart, psize, msgid, group

    def _send_commands(self, plan: tuple) -> None:
        addrs, msgid, payload, pstart, psize, group = plan
        if not addrs:
            return
        buf, _, dgrams = codec.frame_batch([self.fr], np.zeros(msgid.shape[0], dtype=np.int64), msgid, payload, pstart,
                                           psize, MAX_DATAGRAM, group=group)
        view = memoryview(buf)
        for lo, hi, e in dgrams:
            self._sendto(self.sock, view[lo:hi], addrs[e])
        self.messages_sent += msgid.shape[0]

    def wait_tick(self, after: int, timeout_s: float | None = None) -> TickData:
        """Real time: the first tick later than ``after`` whose status came. A real-time swarm
        sends each datagram once: a tick whose batch lost some (a lossy link) is given once its
        status is older than ``_grace_s`` or a later status came, with each missing message
        replaced by that vehicle's last one of this trial (``_patched``: its reward 0, its
        detections none); a tick that cannot be (a vehicle not heard yet in this trial) is
        skipped, its messages kept for the next."""
        deadline = time.monotonic() + (timeout_s if timeout_s is not None else max(5.0, 3 * self.dt_s * 10))
        while time.monotonic() < deadline:
            if self._next is not None and self.trial_key is not None:
                raise self._change_error()
            now = time.monotonic()
            waiting = sorted(t for t in self._rt_status if t > after)
            for j, t in enumerate(waiting):
                st = self._rt_status[t]
                b = self._batches.get(t) or _Batch()
                complete = self._batch_complete(st, b)
                if not complete and j == len(waiting) - 1 and now - self._rt_arrived.get(t, now) < self._grace_s():
                    break  # the newest status: stragglers may still come
                if not complete:
                    pb = self._patched(st, b)
                    if pb is None:  # a vehicle with nothing yet in this trial: its next tick may do
                        self._keep_fill(st, b)
                        del self._rt_status[t]
                        continue
                    self.patched_ticks += 1
                for old in [x for x in self._rt_status if x <= t]:
                    del self._rt_status[old]
                self._keep_fill(st, b)
                return self._tick_data(st, b if complete else pb)
            self.pump(0.02 if not waiting else min(0.02, self._grace_s()))
        raise LinkError(f"no tick after {after} within the timeout")

    def _grace_s(self) -> float:
        """How long a real-time tick's batch may trail its status (the last datagram the swarm sends
        of a tick: what has not come by then was lost, unless a proxy reorders): 2 % of a tick
        period, 2-20 ms."""
        info = self.announced.get(self.trial_key) if self.trial_key else None
        period = self.dt_s / info.speedup if info is not None and info.realtime else self.dt_s
        return min(max(0.02 * period, 0.002), 0.02)

    def _keep_fill(self, st, b: _Batch) -> None:
        """The vehicles' states of this tick, for the ticks that will lack them (``_patched``)."""
        f = self._fill
        for s in range(1, st.n_allies + 1):
            for kind, slot in (("lpn", b.lpn), ("att", b.att), ("ally", b.ally)):
                m = slot.get(s)
                if m is not None:
                    f[(kind, s)] = m
        for k in range(st.n_sensors):
            m = b.sensor.get(codec.SENSOR_SYSID_BASE + 1 + k)
            if m is not None:
                f[("sensor", codec.SENSOR_SYSID_BASE + 1 + k)] = m

    def _patched(self, st, b: _Batch) -> _Batch | None:
        """A complete batch from an incomplete one: a missing LOCAL_POSITION_NED, ATTITUDE,
        CUAS_ALLY_STATE or CUAS_SENSOR_STATE is the vehicle's last of this trial (a state message
        repeated: its reward 0 and no detections), the detection parts that came are kept; None
        if some vehicle has not been heard yet in this trial."""
        f = self._fill
        out = _Batch()
        for s in range(1, st.n_allies + 1):
            for kind, src, dst in (("lpn", b.lpn, out.lpn), ("att", b.att, out.att)):
                m = src.get(s)
                if m is None:
                    m = f.get((kind, s))
                    if m is None:
                        return None
                dst[s] = m
            m = b.ally.get(s)
            if m is None:
                m = f.get(("ally", s))
                if m is None:
                    return None
                r = np.frombuffer(m, dtype=ALLY_DTYPE).copy()
                r["reward"], r["det_parts"] = 0.0, 0
                out.ally[s] = r.tobytes()
            else:
                out.ally[s] = self._parts_that_came(s, m, ALLY_PARTS_AT, b, out)
        for k in range(st.n_sensors):
            s = codec.SENSOR_SYSID_BASE + 1 + k
            m = b.sensor.get(s)
            if m is None:
                m = f.get(("sensor", s))
                if m is None:
                    return None
                out.sensor[s] = (*m[:4], 0, 0)  # not active, no detections
            else:
                out.sensor[s] = self._parts_that_came(s, m, None, b, out)
        return out

    @staticmethod
    def _parts_that_came(s: int, state, parts_at: int | None, b: _Batch, out: _Batch):
        """``state`` (an ally's payload bytes, or a sensor's wire tuple) with its detection parts
        counted again over those in ``b``, which go to ``out`` numbered in order."""
        n = state[parts_at] if parts_at is not None else state[5]
        came = [p for p in range(n) if (s, p) in b.det]
        for j, p in enumerate(came):
            out.det[(s, j)] = b.det[(s, p)]
        if len(came) == n:
            return state
        if parts_at is None:
            return (*state[:5], len(came))
        return state[:parts_at] + bytes([len(came)]) + state[parts_at + 1 :]

    def stats(self) -> dict:
        return {
            "messages_received": self.messages_received,
            "bytes_received": self.bytes_received,
            "messages_sent": self.messages_sent,
            "bytes_sent": self.bytes_sent,
            "retransmits": self.retransmits,
            "patched_ticks": self.patched_ticks,
            "stale_statuses": self.stale_statuses,
            "ignored": dict(self.counters),
            "signing_rejected": self.fr.rejected,
        }

    def close(self) -> None:
        for sock in (self.sock, self.ctrl):
            try:
                sock.close()
            except OSError:
                pass
