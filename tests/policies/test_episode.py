"""The one episode loop (``policies.episode.run_episode``): its hooks, in their order, and how a hook ends a trial."""

from __future__ import annotations

import numpy as np

from policies.episode import EpisodeHooks, run_episode
from policies.evaluate import load_drone_policy
from policies.rollout import Observer
from policies.stack import DecisionStack
from sim_vehicles.inproc import InprocLink
from sim_vehicles.scenario import load_scenario


def _parts():
    sc = load_scenario("decoy")
    link = InprocLink(sc)
    ai, obs_velocity = load_drone_policy("heuristic", sc)
    return link, DecisionStack(sc.params, ai, tactic="closest", obs_velocity=obs_velocity), Observer("tracks", link, sc)


class Log(EpisodeHooks):
    def __init__(self, stop_at: int | None = None, end_at: int | None = None) -> None:
        self.calls: list[tuple[str, int]] = []
        self.stop_at, self.end_at = stop_at, end_at

    def begin(self, tick):
        self.calls.append(("begin", tick.status.tick))

    def stop(self, tick):
        self.calls.append(("stop", tick.status.tick))
        return self.stop_at is not None and tick.status.tick >= self.stop_at

    def before_act(self, tick, tracks):
        self.calls.append(("before_act", tick.status.tick))

    def explore(self, tick):
        self.calls.append(("explore", tick.status.tick))
        return None, None

    def after_act(self, tick, tracks, actions, decision):
        self.calls.append(("after_act", tick.status.tick))
        actions.speed_ratio[:] = 0.0  # the hook's commands are what the link gets
        return actions

    def advance(self, link, actions):
        self.calls.append(("advance", link.status.tick))
        assert np.all(actions.speed_ratio == 0.0)
        if self.end_at is not None and link.status.tick >= self.end_at:
            return None
        return link.step(actions)

    def after_step(self, tick):
        self.calls.append(("after_step", tick.status.tick))

    def end(self, tick):
        self.calls.append(("end", tick.status.tick))


def test_hooks_run_in_order_and_stop_ends_the_trial_before_a_decision():
    link, stack, observer = _parts()
    log = Log(stop_at=3)
    res = run_episode(link, stack, observer, 0, hooks=log)
    per_tick = ["stop", "before_act", "explore", "after_act", "advance", "after_step"]
    want = [("begin", 1)] + [(name, k + (name == "after_step")) for k in (1, 2) for name in per_tick]
    assert log.calls == want + [("stop", 3), ("end", 3)]
    assert res.outcome == "None" and res.ticks == 2  # the world did not end it


def test_advance_none_ends_the_trial_at_the_tick_in_hand():
    link, stack, observer = _parts()
    log = Log(end_at=4)
    res = run_episode(link, stack, observer, 0, hooks=log)
    assert log.calls[-2:] == [("advance", 4), ("end", 4)]
    assert res.ticks == 3 and link.status.tick == 4


def test_a_trial_given_its_first_tick_is_not_reset_again():
    link, stack, observer = _parts()
    first = link.reset(5)
    log = Log(stop_at=2)
    run_episode(link, stack, observer, None, hooks=log, first=first)
    assert log.calls[0] == ("begin", 1) and link.world.tick == 2
