"""The link's vehicle table: what the GCS knows of each system, which address speaks for it,
and which system ids the trial in play has (``VehicleTable``, a part of ``MavlinkLink``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from gcs.link.wire import LPN_DTYPE
from sim_vehicles.protocol import codec

LOST_AFTER_S = 3.0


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


class VehicleTable:
    """``MavlinkLink``'s systems: the state per sysid and the address that owns it (its state,
    ``vehicles`` and the accepted id ranges, is set up by ``MavlinkLink.__init__``)."""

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
        self._bump(
            "packets for a sysid that another address speaks for",
            f"sysid {s} from {addr[0]}:{addr[1]}, while {v.addr[0]}:{v.addr[1]} spoke for it less than "
            f"{LOST_AFTER_S:g} s ago (a second swarm sending to this port, or a restarted one: "
            f"taken over once the first is silent for {LOST_AFTER_S:g} s)",
        )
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

    def allies_online(self) -> list[int]:
        return sorted(s for s, v in self.vehicles.items() if 1 <= s <= codec.MAX_ALLIES and v.link_up)

    def _unknown(self, s: int) -> None:
        g = self._max_sensor - codec.SENSOR_SYSID_BASE
        self._bump(
            "packet from an unknown system",
            f"sysid {s}; the trial's are allies 1..{self._max_ally}"
            + (f", ground radars {codec.SENSOR_SYSID_BASE + 1}..{self._max_sensor}" if g > 0 else "")
            + f" and the clock {codec.CLOCK_SYSID}",
        )

    def _known(self, s):
        """Is ``s`` (a sysid, or an array of them) a system of the trial: an ally, a ground
        sensor or the clock? Before the first trial every ally and sensor id is."""
        return (
            (s <= self._max_ally) | (s == codec.CLOCK_SYSID) | ((s > codec.SENSOR_SYSID_BASE) & (s <= self._max_sensor))
        )
