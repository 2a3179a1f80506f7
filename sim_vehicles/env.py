"""Environments for RL tooling: the drone layer as Gymnasium and PettingZoo environments.

- ``InterceptEnv`` (registered as ``cuas/Intercept-v0``): one ally and its assigned target (the
  closest living enemy). Observation: the relative position target - ally in metres. Action:
  speed ratio in [0, 1] and moving angle in [-pi, pi]. Reward: the ally's share r^i of the paper's
  reward. Effectors fire by rule within r_N (GPS spoofing and, on GCS-controlled targets,
  jamming), heading and EO point at the target, as in the drone layer of the ground station.
- ``parallel_env(scenario="default", seed=None, assign=None)``: a PettingZoo ``ParallelEnv`` with
  one agent per ally (``ally_1`` ...), each assigned an enemy by its tactics layer: the closest
  living one, or ``assign`` passed in from above (``policies.env_tactics.TruthTactic``: ``threat``
  or the learned layer).

Both read the world's truth (they live in ``sim_vehicles``, which knows nothing of the
estimator); the ground station's policies observe tracks instead.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from sim_vehicles.geometry import norm2d, wrap_angle
from sim_vehicles.scenario import Scenario, load_scenario
from sim_vehicles.world import AllyActions, World

OBS_LIMIT_M = 20000.0


def closest_targets(world: World) -> np.ndarray:
    """For every ally the index of its closest living enemy (-1 when none is left)."""
    alive = np.flatnonzero(world.enemies.functional)
    if alive.size == 0:
        return np.full(world.n_allies, -1)
    d = norm2d(world.enemies.pos_m[alive][None, :, :] - world.allies.pos_m[:, None, :])
    return alive[np.argmin(d, axis=1)]


def rule_actions(world: World, targets: np.ndarray, act: AllyActions) -> AllyActions:
    """Fill in what the drone layer does by rule: effectors within r_N, heading and EO on target."""
    a, e, p = world.allies, world.enemies, world.params
    has = targets >= 0
    tpos = np.where(has[:, None], e.pos_m[np.maximum(targets, 0)], a.pos_m)
    rel = tpos - a.pos_m
    dist = norm2d(rel)
    bearing = np.arctan2(rel[:, 1], rel[:, 0])
    near = has & (dist <= p.r_n_m)
    act.spoof = near.copy()
    act.jam = near & e.gcs_controlled[np.maximum(targets, 0)]
    turn = wrap_angle(bearing - a.heading_rad)
    act.heading_rate = np.where(has, np.clip(turn / max(p.v_as_max_rad_s * p.dt_s, 1e-9), -1, 1), 0.0)
    eo_err = wrap_angle(bearing - a.heading_rad - a.eo_rad)
    act.eo_rate = np.where(has, np.clip(eo_err / max(p.v_eo_max_rad_s * p.dt_s, 1e-9), -1, 1), 0.0)
    return act


def relative_obs(world: World, targets: np.ndarray) -> np.ndarray:
    """Relative position target - ally (zeros when there is no target), float32, clipped."""
    a, e = world.allies, world.enemies
    rel = np.where((targets >= 0)[:, None], e.pos_m[np.maximum(targets, 0)] - a.pos_m, 0.0)
    return np.clip(rel, -OBS_LIMIT_M, OBS_LIMIT_M).astype(np.float32)


def _scenario(scenario: Scenario | str) -> Scenario:
    return load_scenario(scenario) if isinstance(scenario, str) else scenario


class InterceptEnv(gym.Env):
    """The drone layer for one ally: fly to the assigned target and neutralize it."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, scenario: Scenario | str = "default", n_enemies: int | None = 1, render_mode: str | None = None):
        sc = _scenario(scenario)
        allies = dataclasses.replace(sc.allies, count=(1, 1))
        enemies = (
            sc.enemies
            if n_enemies is None
            else dataclasses.replace(
                sc.enemies,
                count=(n_enemies, n_enemies),
                decoy=dataclasses.replace(sc.enemies.decoy, count=min(sc.enemies.decoy.count, n_enemies - 1)),
            )
        )
        self.scenario = dataclasses.replace(sc, allies=allies, enemies=enemies)
        self.render_mode = render_mode
        self.observation_space = spaces.Box(-OBS_LIMIT_M, OBS_LIMIT_M, shape=(2,), dtype=np.float32)
        self.action_space = spaces.Box(
            np.array([0.0, -np.pi], dtype=np.float32), np.array([1.0, np.pi], dtype=np.float32)
        )
        self.world: World | None = None
        self.target = -1

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        draw = int(self.np_random.integers(0, 2**63 - 1))
        self.world = World(self.scenario, seed=draw)
        self.target = int(closest_targets(self.world)[0])
        return relative_obs(self.world, np.array([self.target]))[0], self._info(None)

    def _info(self, res) -> dict:
        w = self.world
        return {
            "target": self.target,
            "tick": w.tick,
            "outcome": w.outcome,
            "neutralized": int((~w.enemies.functional).sum()),
        }

    def step(self, action):
        w = self.world
        assert w is not None, "call reset() first"
        act = AllyActions.hold(1, w.n_gr)
        action = np.asarray(action, dtype=float).reshape(2)
        act.speed_ratio = np.array([action[0]])
        act.move_angle_rad = np.array([action[1]])
        targets = np.array([self.target])
        rule_actions(w, targets, act)
        res = w.step(act)
        reward = float(res.ally_rewards[0])
        terminated = res.terminated or not w.allies.functional[0]
        if self.target >= 0 and not w.enemies.functional[self.target] and not terminated:
            self.target = int(closest_targets(w)[0])  # the next target, as the tactics layer would
        obs = relative_obs(w, np.array([self.target]))[0]
        return obs, reward, bool(terminated), bool(res.truncated), self._info(res)

    def render(self):
        if self.render_mode != "rgb_array" or self.world is None:
            return None
        # deferred: matplotlib only when a plot is drawn
        from sim_vehicles.plot import render_frame

        return render_frame(self.world)


def _register() -> None:
    if "cuas/Intercept-v0" not in gym.registry:
        gym.register(id="cuas/Intercept-v0", entry_point="sim_vehicles.env:InterceptEnv", max_episode_steps=None)


_register()


# -- PettingZoo -------------------------------------------------------------------------------

from pettingzoo import ParallelEnv  # noqa: E402


class CuasParallelEnv(ParallelEnv):
    """One agent per ally drone; each agent flies toward the enemy its tactics layer gives it.

    ``assign``: the tactics layer, passed in from above (this package cannot import the policies):
    a callable ``world -> (N,) enemy index per ally, -1 none``, called once per tick, with an
    optional ``reset()`` called at every reset (``policies.env_tactics.TruthTactic("threat" |
    "learned" | "learned:PATH", params)``); default ``closest_targets``, the closest living enemy."""

    metadata = {"name": "cuas_parallel_v0", "render_modes": []}

    def __init__(
        self,
        scenario: Scenario | str = "default",
        seed: int | None = None,
        assign: Callable[[World], np.ndarray] | None = None,
    ):
        self.scenario = _scenario(scenario)
        self.assign = assign if assign is not None else closest_targets
        self.targets = np.zeros(0, dtype=np.int64)
        self._seed = seed
        self.possible_agents = [f"ally_{i + 1}" for i in range(self.scenario.allies.count[1])]
        self.agents: list[str] = []
        self.world: World | None = None
        self._rng = np.random.default_rng(seed)

    @functools.cache  # noqa: B019  (PettingZoo's pattern: one space object per agent)
    def observation_space(self, agent: str) -> spaces.Space:
        return spaces.Box(-OBS_LIMIT_M, OBS_LIMIT_M, shape=(2,), dtype=np.float32)

    @functools.cache  # noqa: B019  (PettingZoo's pattern: one space object per agent)
    def action_space(self, agent: str) -> spaces.Space:
        return spaces.Box(np.array([0.0, -np.pi], dtype=np.float32), np.array([1.0, np.pi], dtype=np.float32))

    def _obs(self) -> dict[str, np.ndarray]:
        w = self.world
        self.targets = np.asarray(self.assign(w), dtype=np.int64).reshape(w.n_allies)  # this tick's assignment
        obs = relative_obs(w, self.targets)
        return {agent: obs[int(agent.split("_")[1]) - 1] for agent in self.agents}

    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self.world = World(self.scenario, seed=int(self._rng.integers(0, 2**63 - 1)))
        self.agents = [f"ally_{i + 1}" for i in range(self.world.n_allies)]
        if hasattr(self.assign, "reset"):
            self.assign.reset()
        return self._obs(), {agent: {} for agent in self.agents}

    def step(self, actions: dict[str, np.ndarray]):
        w = self.world
        act = AllyActions.hold(w.n_allies, w.n_gr)
        for agent, a in actions.items():
            i = int(agent.split("_")[1]) - 1
            a = np.asarray(a, dtype=float).reshape(2)
            act.speed_ratio[i], act.move_angle_rad[i] = a[0], a[1]
        rule_actions(w, self.targets, act)
        res = w.step(act)
        agents = list(self.agents)
        rewards = {ag: float(res.ally_rewards[int(ag.split("_")[1]) - 1]) for ag in agents}
        dead = {ag: not w.allies.functional[int(ag.split("_")[1]) - 1] for ag in agents}
        terminations = {ag: bool(res.terminated or dead[ag]) for ag in agents}
        truncations = {ag: bool(res.truncated) for ag in agents}
        obs = self._obs()
        infos = {ag: {"outcome": w.outcome} for ag in agents}
        self.agents = [ag for ag in agents if not (terminations[ag] or truncations[ag])]
        return obs, rewards, terminations, truncations, infos


def parallel_env(
    scenario: Scenario | str = "default", seed: int | None = None, assign: Callable[[World], np.ndarray] | None = None
) -> CuasParallelEnv:
    """The PettingZoo parallel environment of a scenario (``assign``: its tactics layer, ``CuasParallelEnv``)."""
    return CuasParallelEnv(scenario=scenario, seed=seed, assign=assign)
