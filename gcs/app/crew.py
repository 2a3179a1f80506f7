"""What the ground station decides with, built by whoever starts it (``gcs.cli.gcs.make_station``).

A ``Crew`` is the station's decision stack (supervision > tactics > drone layer) and its observer
(the estimator's tracker, a fresh one every trial) for one scenario, and the same again for the
scenario a swarm switches to between trials (``follow``: the parameters, drones and radars are the
swarm's). The drone layer is loaded once, when the crew is built: a bad ``--policy`` is a
``UserError`` before the station exists.
"""

from __future__ import annotations

from pathlib import Path

from policies.evaluate import load_drone_policy
from policies.rollout import Observer
from policies.stack import DecisionStack
from policies.tactics_net import make_tactic
from sim_vehicles.errors import UserError
from sim_vehicles.scenario import Scenario
from sim_vehicles.ticks import Link


class Crew:
    """The decision stack and the observer of a station on ``link``, for ``scenario``."""

    def __init__(
        self,
        link: Link,
        scenario: Scenario,
        *,
        tactic: str = "closest",
        # closest, threat, learned (the shipped tactics checkpoint) or learned:PATH (policies.tactics_net.make_tactic)
        policy: str = "heuristic",
        learned=None,
        expert=None,
        learned_tactic=None,
    ) -> None:
        """``learned``: the drone layer of a live training (``gcs.app.learning.LiveLearning.policy``)
        instead of ``policy``; ``expert``: its pseudo-human, who flies the drones that explore;
        ``learned_tactic``: the tactics layer of a live training (``LiveTactics.tactic``), named
        ``tactic`` in the records."""
        if learned_tactic is None:  # a bad --tactic or --tactic-policy: a UserError before the station exists
            make_tactic(tactic, scenario.params)
        self.learned_tactic = learned_tactic
        self.expert = expert
        if learned is not None:
            self.ai, self.obs_velocity, policy = learned, learned.obs_velocity, learned.name
        else:
            if policy not in ("heuristic", "pretrained", "away") and not Path(policy).is_file():
                raise UserError(f"--policy {policy!r}: not heuristic, pretrained, nor a checkpoint file")
            try:
                self.ai, self.obs_velocity = load_drone_policy(policy, scenario)
            except UserError:
                raise
            except Exception as exc:  # a file that is not a checkpoint of ours
                raise UserError(f"--policy {policy}: cannot load the checkpoint ({exc})") from None
        self.link = link
        self.tactic = tactic
        self.policy = policy
        self.follow(scenario)

    def follow(self, scenario: Scenario) -> None:
        """A new stack and observer for ``scenario`` (the same drone layer)."""
        self.scenario = scenario
        self.stack = DecisionStack(
            scenario.params,
            self.ai,
            tactic=self.tactic if self.learned_tactic is None else self.learned_tactic,
            expert=self.expert,
            obs_velocity=self.obs_velocity,
        )
        self.observer = Observer("tracks", self.link, scenario)

    def set_policy(self, ai, name) -> None:
        """Fly ``ai`` from now on (a live training's newest checkpoint, between trials)."""
        if ai.obs_velocity != self.obs_velocity:
            raise UserError(f"{name}: a drone layer with another observation than the one flying")
        self.ai = ai
        self.policy = str(name)
        self.stack.ai = ai
