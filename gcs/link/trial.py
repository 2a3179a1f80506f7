"""Which trial the link plays: the swarm's announcements (``SwarmInfo``), a newer trial on the
link (``TrialChanged``), waiting for the swarm, and taking a newer trial over (``adopt``)
(``TrialTracker``, a part of ``MavlinkLink``).
"""

from __future__ import annotations

import time
import zlib
from dataclasses import dataclass

from sim_vehicles.errors import ConfigError, LinkError, TrialChanged
from sim_vehicles.protocol import codec
from sim_vehicles.scenario import Scenario, scenario_from_text
from sim_vehicles.ticks import TickData

KEEP_ANNOUNCED = 8  # trials whose announcement is kept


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
        return (
            f"swarm{where}: {self.scenario.name}, seed {self.seed}, {_count(self.n_allies, 'ally', 'allies')}, "
            f"{_count(self.n_sensors, 'ground radar')}, {clock}"
        )


def _count(n: int, one: str, many: str | None = None) -> str:
    return f"{n} {one if n == 1 else (many or one + 's')}"


class TrialTracker:
    """``MavlinkLink``'s trial in play (``trial_key``), the announcements, and the trial after it."""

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
            self.announced[key] = SwarmInfo(
                session=key[0],
                trial=key[1],
                seed=int(m.seed),
                scenario=scenario,
                digest=digest,
                n_allies=int(m.n_allies),
                n_sensors=int(m.n_sensors),
                speedup=float(m.speedup),
                address=addr,
            )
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
        where = (
            f" ({info.describe()})"
            if info
            else (f" (at {clock.addr[0]}:{clock.addr[1]})" if clock and clock.addr else "")
        )
        return TrialChanged(f"another swarm answers the clock now{where}: the swarm was restarted?")

    def wait_for_clock(self, timeout_s: float | None = None) -> None:
        """Wait until the swarm's clock has been heard (bounded: ``connect_timeout_s``)."""
        limit = self.connect_timeout_s if timeout_s is None else timeout_s
        deadline = time.monotonic() + limit
        while codec.CLOCK_SYSID not in self.vehicles or self.vehicles[codec.CLOCK_SYSID].addr is None:
            if time.monotonic() >= deadline:
                raise LinkError(
                    f"no swarm heard on {self.address[0]}:{self.address[1]} within {limit:g} s "
                    f"(is `cuas swarm` running with --gcs {self.address[0]}:{self.address[1]}?)" + self._signing_hint()
                )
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
                raise LinkError(
                    f"the swarm's clock at {a[0]}:{a[1]} announced no scenario (CUAS_SCENARIO) within "
                    f"{limit:g} s: is it a `cuas swarm` of this version?"
                )
            self.pump(0.05)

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
