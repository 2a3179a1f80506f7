"""The one episode loop: reset, then observe -> decide -> step until the trial is done.

Every run of a trial goes through ``run_episode``: the evaluation (``policies.rollout`` /
``policies.evaluate``), the experiment jobs' episodes (``policies.jobs``, with the operator script
and the trajectory), the learner's trials (``policies.learner``: exploration draws, transitions,
updates) and the ground station (``gcs.app.station``: the operator's console, records, the real-time
wait, pause and quit). What differs is an ``EpisodeHooks`` object; each hook does nothing by
default. Per tick, in this order::

    stop?  ->  tracks = observer(tick)  ->  before_act  ->  explore  ->  stack.act  ->  after_act
           ->  advance (link.step)  ->  after_step

and ``end`` on the trial's last tick. The learner's random draws happen in ``explore`` (before the
decision) and ``after_act`` (grading, batches), in the order its trainings have always made them.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from policies.stack import Decision, DecisionStack
from policies.tracks import TrackArrays
from sim_vehicles.ticks import Link, TickData
from sim_vehicles.world import AllyActions


class Observing(Protocol):
    """Tracks from a tick (``policies.rollout.Observer``: the tracker, or truth), fresh every trial."""

    def reset(self) -> None: ...

    def __call__(self, tick: TickData) -> TrackArrays: ...


@dataclass
class EpisodeResult:
    outcome: str  # the trial's outcome; "None" when it ended before its world did (a hook stopped it)
    ticks: int  # the ticks the world advanced (the reset gives tick 1)
    team_return: float
    neutralized: int
    allies_lost: int


class EpisodeHooks:
    """What a loop adds to the plain trial; subclass and override what you need."""

    def begin(self, tick: TickData) -> None:
        """The trial's first tick (the stack and the observer were just reset)."""

    def stop(self, tick: TickData) -> bool:
        """True ends the trial before this tick's decision (the station: quit, ``--max-ticks``)."""
        return False

    def before_act(self, tick: TickData, tracks: TrackArrays) -> None:
        """Before the decision: the operator's orders into the supervision layer, the console."""

    def explore(self, tick: TickData) -> tuple[np.ndarray | None, np.ndarray | None]:
        """The drones the expert flies and the exploration noise of this tick (the learner's draws)."""
        return None, None

    def after_act(self, tick: TickData, tracks: TrackArrays, actions: AllyActions, decision: Decision) -> AllyActions:
        """The commands to send (the operator's fire orders, pause), and what the decision closes
        (the learner's transitions of the tick before, its updates)."""
        return actions

    def advance(self, link: Link, actions: AllyActions) -> TickData | None:
        """Hand the commands to the link, return the next tick; None ends the trial at this one
        (the station: quit while waiting, another trial on the link)."""
        return link.step(actions)

    def after_step(self, tick: TickData) -> None:
        """The tick the commands led to (the jobs' trajectory)."""

    def end(self, tick: TickData) -> None:
        """The trial's last tick (done, or where a hook ended it); no decision is made for it."""


class _OnTick(EpisodeHooks):
    """``on_tick(tick, tracks, decision)`` after every decision (``run_episode``'s short form)."""

    def __init__(self, on_tick: Callable[[TickData, TrackArrays, Decision], None]) -> None:
        self.on_tick = on_tick

    def after_act(self, tick, tracks, actions, decision):
        self.on_tick(tick, tracks, decision)
        return actions


NO_HOOKS = EpisodeHooks()


def run_episode(
    link: Link,
    stack: DecisionStack,
    observer: Observing,
    seed: int | None,
    on_tick: Callable[[TickData, TrackArrays, Decision], None] | None = None,
    *,
    hooks: EpisodeHooks | None = None,
    first: TickData | None = None,
) -> EpisodeResult:
    """Play one trial to its end (success, defeat, time-out, or where a hook ends it).

    The link is reset with ``seed`` unless ``first`` is the trial's first tick already (the
    station's trial taken over from the link, or reset before it followed the swarm's scenario).
    ``observer`` turns a tick into tracks (``policies.rollout.Observer``); it is reset with the stack.
    """
    if on_tick is not None:
        if hooks is not None:
            raise TypeError("run_episode: on_tick or hooks, not both")
        hooks = _OnTick(on_tick)
    h = hooks if hooks is not None else NO_HOOKS
    tick = link.reset(seed) if first is None else first
    stack.reset()
    observer.reset()
    h.begin(tick)
    total = 0.0
    while not tick.status.done and not h.stop(tick):
        tracks = observer(tick)
        h.before_act(tick, tracks)
        expert_on, noise = h.explore(tick)
        actions, decision = stack.act(tick, tracks, expert_on=expert_on, noise=noise)
        actions = h.after_act(tick, tracks, actions, decision)
        nxt = h.advance(link, actions)
        if nxt is None:
            break
        tick = nxt
        total += tick.status.team_reward
        h.after_step(tick)
    h.end(tick)
    st = tick.status
    return EpisodeResult(
        outcome=str(st.outcome),
        ticks=int(st.tick - 1),
        team_return=total,
        neutralized=int(st.neutralized),
        allies_lost=int(st.allies_lost),
    )
