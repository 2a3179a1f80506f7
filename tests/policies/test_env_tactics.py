"""The PettingZoo env with the policies' tactics layers passed in from above (``policies.env_tactics``)."""

from __future__ import annotations

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

from policies.env_tactics import TruthTactic
from sim_vehicles import env as envs
from sim_vehicles.attacker import ROLE_THREAT
from sim_vehicles.errors import UserError
from sim_vehicles.scenario import load_scenario

DECOY = load_scenario("decoy")


@pytest.mark.parametrize("spec", ["threat", "learned"])
def test_the_env_with_a_tactic_passes_the_conformance_test(spec):
    parallel_api_test(envs.parallel_env("decoy", seed=0, assign=TruthTactic(spec, DECOY.params)), num_cycles=100)


def targets_of_the_threat(assign, ticks: int = 60) -> int:
    """Ticks (of the first ``ticks``, every ally pursuing its target) in which some ally's target is a real threat."""
    env = envs.parallel_env("decoy", seed=0, assign=assign)
    obs, _ = env.reset(seed=0)
    hits = 0
    for _ in range(ticks):
        threat = env.world.enemies.role == ROLE_THREAT
        hits += bool(threat[env.targets[env.targets >= 0]].any())
        actions = {ag: np.array([1.0, np.arctan2(o[1], o[0])], dtype=np.float32) for ag, o in obs.items()}
        obs, _, term, trunc, _ = env.step(actions)
        if not env.agents:
            break
    return hits


def test_closest_sends_every_drone_after_the_decoys_threat_and_learned_send_some_at_the_threat():
    assert targets_of_the_threat(None) == 0  # the default: closest living enemy, the decoys
    assert targets_of_the_threat(TruthTactic("threat", DECOY.params)) >= 30
    assert targets_of_the_threat(TruthTactic("learned", DECOY.params)) >= 30  # the shipped tactics checkpoint


def test_a_bad_tactic_is_a_user_error():
    with pytest.raises(UserError, match="nearest"):
        TruthTactic("nearest", DECOY.params)
