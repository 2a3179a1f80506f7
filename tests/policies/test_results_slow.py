"""The issue's results, as long tests (``pytest -m slow``); the measured figures are in docs/learning.md."""

import pytest

from policies import checkpoint
from policies.evaluate import evaluate
from policies.train_config import TrainConfig
from policies.training import train


def test_pretrained_checkpoint_loads():
    actor, obs_velocity, cfg = checkpoint.load_policy(checkpoint.pretrained_path())
    assert cfg["advice"] == 0.2 and cfg["trials"] == 300 and obs_velocity is False


@pytest.mark.slow
def test_heuristic_threat_default_200_episodes():
    assert evaluate(scenario="default", tactic="threat", policy="heuristic", episodes=200)["success_rate"] >= 0.9


@pytest.mark.slow
def test_pretrained_transfers_to_overloaded():
    assert evaluate(scenario="overloaded", tactic="threat", policy="pretrained", episodes=20)["success_rate"] >= 0.9


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_twenty_percent_advice_reaches_80_percent_within_300_trials(tmp_path, seed):
    cfg = TrainConfig(link="inproc", advice=0.2, trials=300, seed=seed)
    train(cfg, tmp_path / "run")
    res = evaluate(scenario="default", tactic="threat", policy=str(tmp_path / "run" / "policy.pt"), episodes=50, seed=1)
    assert res["success_rate"] >= 0.8


@pytest.mark.slow
def test_q_filter_protects_against_a_bad_expert(tmp_path):
    """Advice from an expert that flies away from the target: without the Q-filter the actor
    imitates it; with it, the imitation term is switched off where the critic knows better."""
    rates = {}
    for qf in (False, True):
        cfg = TrainConfig(
            link="inproc", observation="truth", expert="away", advice=0.5, beta=0.2, trials=40, seed=0, q_filter=qf
        )
        out = tmp_path / f"qf{int(qf)}"
        train(cfg, out)
        rates[qf] = evaluate(
            scenario="default", policy=str(out / "policy.pt"), episodes=20, seed=1, observation="truth"
        )["success_rate"]
    assert rates[True] >= rates[False] + 0.3, rates
