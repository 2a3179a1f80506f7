"""Episodes over a ``Link``: link -> tracker -> decision stack -> commands, tick after tick.

``Observer`` turns a tick's data into ``TrackArrays``: through the estimator's tracker from the
scans (``tracks``, the default), or from the world's truth (``truth``, an ablation available only
on the in-process link, which owns the world). ``run_episode`` (``policies.episode``: the one
episode loop, here for its callers) plays one trial to its end; ``LinkFactory`` is what builds the
link named by ``--link`` (``inproc_link`` here, the ground station's ``gcs.link.launch.make_link``
for both links).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from estimator.tracker import Tracker, Tracks
from policies.episode import EpisodeHooks, EpisodeResult, run_episode
from policies.tracks import TrackArrays, from_tracker, from_truth
from sim_vehicles.errors import UserError
from sim_vehicles.inproc import InprocLink
from sim_vehicles.scenario import Scenario
from sim_vehicles.ticks import Link, TickData

__all__ = [
    "EpisodeHooks",
    "EpisodeResult",
    "LINKS",
    "LinkFactory",
    "OBSERVATIONS",
    "Observer",
    "inproc_link",
    "make_tracker",
    "run_episode",
    "summarize",
]

OBSERVATIONS = ("tracks", "truth")
LINKS = ("mavlink", "inproc")
LinkFactory = Callable[[str, "Scenario | str"], Link]
"""Builds the link named by ``--link`` for a scenario (a name or YAML path for ``mavlink``)."""


def inproc_link(kind: str, scenario: Scenario | str) -> Link:
    """The default ``make_link`` of the policies' runs: the in-process link. A MAVLink link is the
    ground station's (``gcs.link.launch.make_link``), passed in by whoever runs from the ``cuas``
    command."""
    if kind == "inproc":
        return InprocLink(scenario)
    if kind in LINKS:
        raise UserError(f"--link {kind}: this run was not given the ground station's links; use --link inproc")
    raise UserError(f"--link {kind!r}: not one of {', '.join(LINKS)}")


class Observer:
    """Tracks for the policy layers, from the tracker (default) or from truth; a fresh tracker
    every trial (``reset``). ``last``: the tracker's own output of the last call (covariances,
    confirmation; the station's viewer), None from truth."""

    def __init__(self, mode: str, link: Link, scenario: Scenario) -> None:
        if mode not in OBSERVATIONS:
            raise UserError(f"--observation {mode!r}: not one of {', '.join(OBSERVATIONS)}")
        if mode == "truth" and not hasattr(link, "world"):
            raise UserError(
                "--observation truth needs the in-process link (--link inproc): the GCS never sees truth over MAVLink"
            )
        self.mode = mode
        self.link = link
        self.scenario = scenario
        self.tracker: Tracker | None = None
        self.last: Tracks | None = None

    def reset(self) -> None:
        self.last = None
        if self.mode == "tracks":
            self.tracker = make_tracker(self.scenario)

    def __call__(self, tick: TickData) -> TrackArrays:
        if self.mode == "truth":
            return from_truth(self.link.world)  # type: ignore[attr-defined]
        self.last = tracks = self.tracker.step(tick.t_s, tick.scans, tick.allies.pos_m[tick.allies.functional])
        return from_tracker(tracks)


def make_tracker(scenario: Scenario) -> Tracker:
    """The estimator's tracker with the scenario's measurement noise (default tracker config)."""
    return Tracker(sensor_params=scenario.params)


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
