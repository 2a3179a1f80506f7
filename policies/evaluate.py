"""Evaluation: success rate of a tactic and a drone-layer policy on a scenario, held-out seeds.

Evaluation seeds are ``seed * 100_000 + i`` (below 2^31); training trials use seeds from 2^31
up (``policies.train_config.trial_seed``), so an evaluation never replays a training trial.
"""

from __future__ import annotations

from policies import checkpoint
from policies.experts import ActorPolicy, Heuristic, load_expert
from policies.rollout import EpisodeResult, LinkFactory, Observer, inproc_link, run_episode, summarize
from policies.stack import DecisionStack
from policies.tactics_net import TACTIC_CHOICES
from sim_vehicles.errors import UserError
from sim_vehicles.scenario import Scenario, load_scenario


def eval_seed(seed: int, i: int) -> int:
    return seed * 100_000 + i


def load_drone_policy(spec: str, scenario: Scenario):
    """``heuristic``, ``pretrained`` or a checkpoint path -> (policy, obs_velocity)."""
    p = scenario.params
    if spec == "heuristic":
        return Heuristic(p.v_sr_max_m_s, p.dt_s), False
    if spec == "away":
        return load_expert("away"), False
    path = checkpoint.pretrained_path() if spec == "pretrained" else spec
    if spec == "pretrained" and not checkpoint.pretrained_path().exists():
        raise UserError("--policy pretrained: no checkpoint shipped in this build")
    actor, obs_velocity, _ = checkpoint.load_policy(path)
    return ActorPolicy(actor, obs_velocity, name=spec), obs_velocity


def evaluate(
    *,
    scenario: str | Scenario = "default",
    tactic: str = "threat",
    policy: str = "heuristic",
    episodes: int = 100,
    seed: int = 0,
    link: str = "inproc",
    observation: str = "tracks",
    link_obj=None,
    on_episode=None,
    make_link: LinkFactory = inproc_link,
) -> dict:
    """Play ``episodes`` trials; returns the figures of ``cuas eval --json`` (plus ``outcomes``).
    The trials run on ``link_obj``, or on a link that ``make_link`` builds for ``link``."""
    if episodes < 1:
        raise UserError(f"--episodes {episodes}: at least 1")
    if tactic not in TACTIC_CHOICES and not tactic.startswith("learned:"):
        raise UserError(f"--tactic {tactic!r}: not one of {', '.join(TACTIC_CHOICES)}")
    sc = load_scenario(scenario) if isinstance(scenario, str) else scenario
    ai, obs_velocity = load_drone_policy(policy, sc)
    own = link_obj is None
    lk = make_link(link, scenario if (link == "mavlink" and isinstance(scenario, str)) else sc) if own else link_obj
    try:
        observer = Observer(observation, lk, sc)
        stack = DecisionStack(sc.params, ai, tactic=tactic, obs_velocity=obs_velocity, require_link_up=False)
        results: list[EpisodeResult] = []
        for i in range(episodes):
            r = run_episode(lk, stack, observer, eval_seed(seed, i))
            results.append(r)
            if on_episode is not None:
                on_episode(i, r, results)
    finally:
        if own:
            lk.close()
    out = summarize(results)
    out["outcomes"] = [r.outcome for r in results]
    return out
