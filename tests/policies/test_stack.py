"""The decision stack: one tick's commands, source tags, operator injection, a whole episode."""

import numpy as np
import pytest

from gcs.link.inproc import InprocLink
from policies.experts import Away, Heuristic
from policies.rollout import Observer, run_episode, summarize
from policies.stack import DecisionStack
from policies.supervision import Source
from policies.tracks import from_truth
from sim_vehicles.scenario import load_scenario


@pytest.fixture
def setup():
    sc = load_scenario("default")
    link = InprocLink(sc)
    tick = link.reset(11)
    stack = DecisionStack(sc.params, Heuristic(), tactic="threat", expert=Away())
    return sc, link, tick, stack


def test_every_drone_gets_a_target_and_an_ai_tag(setup):
    sc, link, tick, stack = setup
    tracks = from_truth(link.world)
    actions, dec = stack.act(tick, tracks)
    n = len(tick.allies)
    assert actions.speed_ratio.shape == (n,)
    assert dec.has_target.all() and set(dec.target_id) <= set(tracks.ids)
    assert (dec.assign_source == Source.AI).all() and (dec.motion_source == Source.AI).all()


def test_expert_and_operator_commands_are_tagged(setup):
    sc, link, tick, stack = setup
    tracks = from_truth(link.world)
    n = len(tick.allies)
    expert_on = np.zeros(n, dtype=bool)
    expert_on[0] = True
    stack.supervisor.resize(n)
    stack.supervisor.move(1, 0.5, 1.25)
    other = int(tracks.ids[-1])
    stack.supervisor.assign(2, other)
    actions, dec = stack.act(tick, tracks, expert_on=expert_on)
    assert dec.motion_source[0] == Source.EXPERT
    assert dec.motion_source[1] == Source.OPERATOR
    assert actions.speed_ratio[1] == 0.5 and actions.move_angle_rad[1] == pytest.approx(1.25)
    assert dec.assign_source[2] == Source.OPERATOR and dec.target_id[2] == other
    # the expert (Away) flies drone 0 away from its target
    rel = dec.rel_m[0]
    assert np.cos(actions.move_angle_rad[0] - np.arctan2(rel[1], rel[0])) < -0.99


def test_heuristic_threat_wins_a_few_trials_on_truth():
    sc = load_scenario("default")
    link = InprocLink(sc)
    stack = DecisionStack(sc.params, Heuristic(), tactic="threat")
    obs = Observer("truth", link, sc)
    res = summarize([run_episode(link, stack, obs, s) for s in range(3)])
    assert res["success_rate"] == 1.0
