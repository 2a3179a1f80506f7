"""What the GCS-side stack receives each tick, and the interface every link implements.

The GCS never sees enemy truth: ``TickData`` carries the allies' own telemetry, the sensors'
scans (positions without identities) and the trial status (outcome, rewards) of the simulation
clock. Commands are ``AllyActions`` rows indexed like ``AlliesView`` (sysid = index + 1).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from sim_vehicles.protocol import codec
from sim_vehicles.scans import KIND_CODES, Scan, ScanList
from sim_vehicles.scenario import Scenario
from sim_vehicles.world import AllyActions

SLOT_KINDS = (
    ("dr", "drone_radar", codec.A_RADAR_ACTIVE),
    ("eo", "eo", codec.A_EO_ACTIVE),
    ("rf", "rf", codec.A_RF_ACTIVE),
)
SLOT_BITS = np.array([bit for _, _, bit in SLOT_KINDS], dtype=np.int64)
SLOT_CODES = np.array([KIND_CODES[kind] for _, kind, _ in SLOT_KINDS], dtype=np.int64)
GR_CODE = KIND_CODES["ground_radar"]
STATUS_BITS = np.array([codec.A_FUNCTIONAL, codec.A_RADAR_ON, codec.A_EMP_USED], dtype=np.int64)


@dataclass
class AlliesView:
    """The allies as their telemetry reports them (index i is the vehicle with sysid i + 1)."""

    sysid: np.ndarray  # (N,) int
    pos_m: np.ndarray  # (N, 2) local frame, x east, y north
    vel_m_s: np.ndarray  # (N, 2)
    heading_rad: np.ndarray  # (N,)
    eo_rad: np.ndarray  # (N,) EO angle relative to the heading
    functional: np.ndarray  # (N,) bool
    radar_on: np.ndarray  # (N,) bool
    emp_used: np.ndarray  # (N,) bool
    link_up: np.ndarray  # (N,) bool: heartbeats arriving
    since_heartbeat_s: np.ndarray  # (N,) time since the last heartbeat

    def __len__(self) -> int:
        return int(self.sysid.shape[0])


@dataclass
class TrialStatus:
    """The simulation clock's report for the tick that just ran."""

    tick: int  # the tick now reached (the world's t)
    outcome: str | None  # success | defeat | timeout | None while running
    team_reward: float  # r(x_t, u_t) of the step that led here
    ally_rewards: np.ndarray  # (N,) the same, per ally
    neutralized: int  # enemies neutralized so far (effectors and lost links)
    allies_lost: int  # allies no longer functional

    @property
    def done(self) -> bool:
        return self.outcome is not None


@dataclass
class TickData:
    """Everything the GCS learns at one tick."""

    t_s: float
    allies: AlliesView
    scans: list[Scan]
    status: TrialStatus


class Announcement(Protocol):
    """What the world at the far end of a link announced of the trial in play (``MavlinkLink.swarm``)."""

    session: int  # the swarm process
    trial: int  # its trial
    seed: int
    scenario: Scenario  # every parameter, as the swarm runs it
    n_sensors: int  # ground radars
    speedup: float  # 0: lockstep

    @property
    def realtime(self) -> bool: ...


class Link(Protocol):
    """What a ground station needs of a link to one world, and what every link implements.

    A lockstep link (``realtime`` False: the in-process link, a ``--lockstep`` swarm) advances its
    world one tick per ``step``. A real-time link's world ticks by itself: the station answers each
    tick, ``step`` being ``send`` (the commands go out at once) then ``wait_tick`` (the next tick),
    so that the station can do its bookkeeping and time its loop in between. Errors: ``LinkError``
    (no answer in time), ``TrialChanged`` (the link carries another trial than the one in play).
    """

    scenario: Scenario
    realtime: bool
    """The world ticks by itself (read from the far end at every ``reset``/``adopt``)."""
    swarm: Announcement | None
    """What the far end announced of the trial in play; None for a link that owns its world."""

    @property
    def status(self) -> TrialStatus | None:
        """The trial status of the latest tick the link gave (None before the first)."""
        ...

    def reset(self, seed: int | None) -> TickData:
        """Start a new trial of the link's scenario with ``seed``; returns tick 1's data."""
        ...

    def step(self, commands: AllyActions) -> TickData:
        """Send the commands for this tick, advance the world one tick, return the new data."""
        ...

    def send(self, commands: AllyActions) -> int:
        """Real time: send this tick's commands and return at once with the tick they answer; the
        next tick comes from ``wait_tick(after=that tick)``. A lockstep link raises ``LinkError``."""
        ...

    def wait_tick(self, after: int, timeout_s: float | None = None) -> TickData:
        """Real time: the first tick later than ``after`` (``LinkError`` if none came within
        ``timeout_s``; call again to wait on). A lockstep link raises ``LinkError``."""
        ...

    def adopt(self, timeout_s: float | None = None) -> TickData:
        """Real time: take over the newer trial on the link (after ``TrialChanged``) from its first
        complete tick, without resetting it (``LinkError`` if none is there, or on a timeout)."""
        ...

    def pump(self, timeout_s: float = 0.0) -> int:
        """Service the link for up to ``timeout_s`` without a tick (heartbeats, arrivals)."""
        ...

    def heartbeat_states(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """Allies 1..n now: link up (bool), seconds since their last heartbeat."""
        ...

    def tap(self, wrap: Callable[[Any], Any]) -> list:
        """Put ``wrap(sock)`` in place of every socket the link reads and sends on (its data socket
        first): a tlog of the traffic and the loop's latency probe. Returns the wrappers ([] for a
        link without sockets)."""
        ...

    def close(self) -> None: ...


def tick_data_from_wire(
    tick: int,
    dt_s: float,
    allies: codec.AllyWire,
    gr_pos_m: np.ndarray,
    gr_active: np.ndarray,
    det: codec.DetWire,
    outcome: str | None,
    team_reward: float,
    neutralized: int,
    allies_lost: int,
    link_up: np.ndarray | None = None,
    since_heartbeat_s: np.ndarray | None = None,
) -> TickData:
    """Build what the GCS sees from the values that crossed the wire (the MAVLink link; the
    in-process link computes the same in one call, ``InprocLink._data``)."""
    n = allies.north_m.shape[0]
    gr_pos_m = np.asarray(gr_pos_m, dtype=np.float64).reshape(-1, 2)
    n_gr = gr_pos_m.shape[0]
    t_s = tick * dt_s
    k = codec.framing_kernels()
    # positions and velocities in the local frame (wire_pos_local, wire_vel_local), the heading
    # (yaw_to_heading), the status bits: one compiled pass
    pos, vel, heading, state = k.allies_view(
        allies.north_m, allies.east_m, allies.vn_m_s, allies.ve_m_s, allies.yaw_rad, allies.flags, STATUS_BITS
    )
    spos_all = np.concatenate((gr_pos_m, pos))  # every endpoint's position: radars, then allies
    # rows are sorted by endpoint, then by slot within an endpoint: one search finds every scan
    key = det.endpoint * 4 + codec.info_slot(det.info)
    b = np.searchsorted(key, np.arange((n_gr + n) * 4 + 1))
    # the active sensors in order: the ground radars, then each ally's slots (radar, EO, RF)
    gr_on = np.asarray(gr_active, dtype=bool).reshape(n_gr)
    owner, lo, hi, codes, ally, slot = k.scan_layout(b, allies.flags, SLOT_BITS, SLOT_CODES, gr_on, GR_CODE, n_gr)
    # each scan's detections in the local frame (codec.offsets_to_local, info_payload), compiled
    det_pos, payload = k.scan_detections(
        lo,
        hi,
        np.asarray(det.endpoint, dtype=np.int64),
        np.asarray(det.offsets, dtype=np.int16),
        np.asarray(det.info, dtype=np.uint8),
        spos_all,
        det.res_mm / 1000.0,
    )
    return assemble_tick(
        tick,
        t_s,
        n_gr,
        pos,
        vel,
        heading,
        allies.eo_rad.copy(),
        state,
        spos_all.take(owner, axis=0),
        hi - lo,
        codes,
        det_pos,
        payload,
        owner,
        ally,
        slot,
        allies.reward.astype(float),
        outcome,
        team_reward,
        neutralized,
        allies_lost,
        link_up,
        since_heartbeat_s,
    )


def assemble_tick(
    tick: int,
    t_s: float,
    n_gr: int,
    pos,
    vel,
    heading,
    eo,
    state,
    sensor_pos,
    lens,
    codes,
    det_pos,
    payload,
    owner,
    ally,
    slot,
    ally_rewards,
    outcome,
    team_reward,
    neutralized,
    allies_lost,
    link_up=None,
    since_heartbeat_s=None,
) -> TickData:
    """``TickData`` from the view's arrays (``tick_data_from_wire``, or the in-process link's one
    compiled pass, ``kernels.inproc_view``): the allies' (``state``: functional, radar on, EMP
    used) and the scans' (per scan its sensor's position, its detections' count and kind code,
    the detections' positions and payloads; ``owner`` its endpoint, ``ally, slot`` of the allies')."""
    n = pos.shape[0]
    view = AlliesView(
        sysid=np.arange(1, n + 1),
        pos_m=pos,
        vel_m_s=vel,
        heading_rad=heading,
        eo_rad=eo,
        functional=state[0],
        radar_on=state[1],
        emp_used=state[2],
        link_up=np.ones(n, dtype=bool) if link_up is None else link_up,
        since_heartbeat_s=np.zeros(n) if since_heartbeat_s is None else since_heartbeat_s,
    )

    def sensor_ids() -> list[str]:  # built only if a consumer reads the Scan objects
        return [f"gr-{g + 1}" for g in owner[: owner.shape[0] - ally.shape[0]].tolist()] + [
            f"{SLOT_KINDS[s][0]}-{i + 1}" for i, s in zip(ally.tolist(), slot.tolist())
        ]

    scans = ScanList.from_flat(t_s, sensor_ids, codes, sensor_pos, lens, det_pos, payload)
    status = TrialStatus(
        tick=tick,
        outcome=outcome,
        team_reward=float(team_reward),
        ally_rewards=ally_rewards,
        neutralized=int(neutralized),
        allies_lost=int(allies_lost),
    )
    return TickData(t_s=t_s, allies=view, scans=scans, status=status)
