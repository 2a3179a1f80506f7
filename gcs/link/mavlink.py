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

The link is one class of parts, each in a module of its own: the vehicle table
(``vehicles_table``), receiving (``receive``), the batches (``batches``), the trial in play
(``trial``), the clock's requests (``lockstep``), sending (``commands``), real-time ticks
(``realtime``); the wire layouts are in ``wire``.
"""

from __future__ import annotations

import select
import socket
import sys

import numpy as np

from gcs.link.batches import BatchReader, _Batch
from gcs.link.commands import Sender
from gcs.link.lockstep import Lockstep
from gcs.link.realtime import RealTime
from gcs.link.receive import BULK_MIN, Receiver
from gcs.link.trial import SwarmInfo, TrialTracker
from gcs.link.vehicles_table import VehicleState, VehicleTable
from gcs.link.wire import (
    ALLY_DTYPE,
    ATT_DTYPE,
    HOT_IDS,
    ID_ALLY,
    ID_ATTITUDE,
    ID_DET,
    ID_LPN,
    ID_SENSOR,
    ID_STATUS,
    LPN_DTYPE,
    Status,
)
from sim_vehicles.protocol import codec
from sim_vehicles.protocol.busypoll import DEFAULT_BUDGET_S, BusyPoll
from sim_vehicles.scenario import Scenario, load_scenario
from sim_vehicles.ticks import TrialStatus


class MavlinkLink(VehicleTable, Receiver, TrialTracker, BatchReader, Lockstep, Sender, RealTime):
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
        self.fr = codec.Framer(
            self.mav, raw_ids=(ID_SENSOR, ID_STATUS), payload_ids=(ID_ATTITUDE, ID_LPN, ID_ALLY, ID_DET)
        )
        self.bulk_min = BULK_MIN
        self._plan_cache: dict = {}  # the commands' layout per set of vehicles (``_command_plan``)
        sp = self.fr.spec
        for mid, dt in ((ID_LPN, LPN_DTYPE), (ID_ATTITUDE, ATT_DTYPE), (ID_ALLY, ALLY_DTYPE)):
            assert sp(mid).size == dt.itemsize and sp(mid).struct.format.lstrip("<") == "".join(
                dt.fields[n][0].char for n in dt.names
            ), mid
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

    @property
    def status(self) -> TrialStatus | None:
        """The trial status of the latest tick the link gave (None before the first)."""
        return self._last_status

    def tap(self, wrap) -> list:
        """Put ``wrap(sock)`` in place of the data socket and the clock's (a tlog of every packet,
        the station's latency probe); returns the two wrappers, the data socket's first."""
        self.sock, self.ctrl = wrap(self.sock), wrap(self.ctrl)
        return [self.sock, self.ctrl]

    def _signing_hint(self) -> str:
        """What the failure messages add when the packets' signing is a likely cause."""
        if self.fr.rejected:
            return (
                f"; {self.fr.rejected} packets were rejected as unsigned or wrongly signed: "
                "does --signing-key name the swarm's key?"
            )
        if self.signed_in and self.mav.signing.secret_key is None:
            return "; the swarm signs its packets and rejects unsigned commands: give the GCS its --signing-key"
        return ""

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
