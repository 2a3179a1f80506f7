"""Episodes over a ``Link``: link -> tracker -> decision stack -> commands, tick after tick.

``Observer`` turns a tick's data into ``TrackArrays``: through the estimator's tracker from the
scans (``tracks``, the default), or from the world's truth (``truth``, an ablation available only
on the in-process link, which owns the world). ``run_episode`` plays one trial to its end;
``make_link`` builds the link named by ``--link``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from gcs.link.base import Link, TickData
from policies.stack import Decision, DecisionStack
from policies.tracks import TrackArrays, from_tracker, from_truth
from sim_vehicles.config import UserError
from sim_vehicles.scenario import Scenario

OBSERVATIONS = ("tracks", "truth")
LINKS = ("mavlink", "inproc")


class SwarmLink:
    """``--link mavlink`` for headless runs: a ``cuas swarm --lockstep`` subprocess and the GCS's
    ``MavlinkLink`` to it on a free local port; ``close`` stops both."""

    def __init__(self, scenario_ref: str) -> None:
        from gcs.link.bench import start_swarm
        from gcs.link.mavlink import MavlinkLink

        self.link = MavlinkLink(scenario_ref, listen=("127.0.0.1", 0), quiet=True)
        self.scenario = self.link.scenario
        self.proc = start_swarm(scenario_ref, self.link.address[1])

    def reset(self, seed: int | None) -> TickData:
        # Work-around (reported): MavlinkLink narrows the sysids it accepts to the current trial's
        # allies and sensors and does not widen them again on reset, so a trial with more allies
        # than the one before never completes its first batch. Widen them before every reset.
        from gcs.protocol import codec

        if hasattr(self.link, "_max_ally"):
            self.link._max_ally, self.link._max_sensor = codec.MAX_ALLIES, codec.CLOCK_SYSID - 1
        return self.link.reset(seed)

    def step(self, commands) -> TickData:
        return self.link.step(commands)

    def close(self) -> None:
        from gcs.link.bench import stop

        if self.proc is not None:
            stop(self.proc)
            self.proc = None
        self.link.close()


def make_link(kind: str, scenario: Scenario | str) -> Link:
    """The link named by ``--link``; ``mavlink`` starts a lockstep ``cuas swarm`` subprocess.

    For ``mavlink`` pass the scenario's name or YAML path (the swarm process loads it too).
    """
    if kind == "inproc":
        from gcs.link.inproc import InprocLink

        return InprocLink(scenario)
    if kind == "mavlink":
        try:
            import gcs.link.mavlink  # noqa: F401
        except ImportError:
            raise UserError("--link mavlink: the MAVLink link is not available in this build; use --link inproc") from None
        if not isinstance(scenario, str):
            raise UserError("--link mavlink needs the scenario as a name or a YAML file (the swarm loads it)")
        if len(scenario.encode()) > 64:
            raise UserError(f"--link mavlink: the scenario reference {scenario!r} is longer than the 64 bytes "
                            "the clock message carries; use a shorter path")
        return SwarmLink(scenario)
    raise UserError(f"--link {kind!r}: not one of {', '.join(LINKS)}")


def tracker_available() -> bool:
    try:
        import estimator.tracker  # noqa: F401
    except ImportError:
        return False
    return True


class Observer:
    """Tracks for the policy layers, from the tracker (default) or from truth."""

    def __init__(self, mode: str, link: Link, scenario: Scenario) -> None:
        if mode not in OBSERVATIONS:
            raise UserError(f"--observation {mode!r}: not one of {', '.join(OBSERVATIONS)}")
        if mode == "truth" and not hasattr(link, "world"):
            raise UserError("--observation truth needs the in-process link (--link inproc): the GCS never sees truth over MAVLink")
        if mode == "tracks" and not tracker_available():
            raise UserError("--observation tracks: the estimator's tracker is not available in this build; use --observation truth")
        self.mode = mode
        self.link = link
        self.scenario = scenario
        self.tracker = None

    def reset(self) -> None:
        if self.mode == "tracks":
            from estimator.tracker import Tracker

            self.tracker = make_tracker(Tracker, self.scenario)

    def __call__(self, tick: TickData) -> TrackArrays:
        if self.mode == "truth":
            return from_truth(self.link.world)  # type: ignore[attr-defined]
        tracks = self.tracker.step(tick.t_s, tick.scans, tick.allies.pos_m[tick.allies.functional])
        return from_tracker(tracks)


def make_tracker(Tracker, scenario: Scenario):
    """The estimator's tracker with the scenario's measurement noise (default tracker config)."""
    return Tracker(sensor_params=scenario.params)


@dataclass
class EpisodeResult:
    outcome: str
    ticks: int
    team_return: float
    neutralized: int
    allies_lost: int


def run_episode(
    link: Link,
    stack: DecisionStack,
    observer: Observer,
    seed: int,
    on_tick: Callable[[TickData, TrackArrays, Decision], None] | None = None,
) -> EpisodeResult:
    """Play one trial to its end (success, defeat or time-out) and return its outcome."""
    tick = link.reset(seed)
    stack.reset()
    observer.reset()
    total = 0.0
    while not tick.status.done:
        tracks = observer(tick)
        actions, decision = stack.act(tick, tracks)
        if on_tick is not None:
            on_tick(tick, tracks, decision)
        tick = link.step(actions)
        total += tick.status.team_reward
    return EpisodeResult(
        outcome=str(tick.status.outcome), ticks=int(tick.status.tick - 1), team_return=total,
        neutralized=int(tick.status.neutralized), allies_lost=int(tick.status.allies_lost),
    )


def summarize(results: list[EpisodeResult]) -> dict:
    """The figures of ``cuas eval --json``."""
    ok = np.array([r.outcome == "success" for r in results], dtype=float)
    return {
        "episodes": len(results),
        "success_rate": float(ok.mean()) if ok.size else 0.0,
        "success_std": float(ok.std()) if ok.size else 0.0,
        "defeats": int(sum(r.outcome == "defeat" for r in results)),
        "timeouts": int(sum(r.outcome == "timeout" for r in results)),
        "mean_steps": float(np.mean([r.ticks for r in results])) if results else 0.0,
    }
