"""The RL environments pass their own conformance suites and are deterministic under a seed."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import parallel_api_test

import sim_vehicles.env as envs


def test_gymnasium_check_env():
    env = gym.make("cuas/Intercept-v0")
    check_env(env.unwrapped, skip_render_check=True)


def test_gymnasium_render_rgb_array():
    env = gym.make("cuas/Intercept-v0", render_mode="rgb_array")
    env.reset(seed=0)
    img = env.render()
    assert img.ndim == 3 and img.shape[2] == 3 and img.dtype == np.uint8


@pytest.mark.parametrize("scenario", ["default", "decoy"])
def test_pettingzoo_parallel_api(scenario):
    parallel_api_test(envs.parallel_env(scenario, seed=0), num_cycles=200)


def _gym_rollout(seed):
    env = gym.make("cuas/Intercept-v0")
    obs, _ = env.reset(seed=seed)
    env.action_space.seed(seed)
    out = [obs]
    for _ in range(100):
        obs, r, term, trunc, _ = env.step(env.action_space.sample())
        out.append(np.append(obs, r))
        if term or trunc:
            break
    return out


def test_gymnasium_same_seed_determinism():
    a, b, c = _gym_rollout(5), _gym_rollout(5), _gym_rollout(6)
    assert len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b))
    assert not np.array_equal(a[0], c[0])


def test_pettingzoo_same_seed_determinism():
    def rollout(seed):
        env = envs.parallel_env("default", seed=seed)
        obs, _ = env.reset(seed=seed)
        trace = []
        for _ in range(50):
            acts = {ag: np.array([1.0, np.arctan2(o[1], o[0])], dtype=np.float32) for ag, o in obs.items()}
            obs, rew, term, trunc, _ = env.step(acts)
            trace.append(sorted(rew.items()))
            if not env.agents:
                break
        return trace

    assert rollout(3) == rollout(3)


def test_intercept_env_pursuit_neutralizes():
    env = gym.make("cuas/Intercept-v0")
    obs, info = env.reset(seed=1)
    for _ in range(2000):
        dist = float(np.hypot(*obs))
        act = np.array([min(1.0, dist / 10.0), np.arctan2(obs[1], obs[0])], dtype=np.float32)
        obs, r, term, trunc, info = env.step(act)
        if term or trunc:
            break
    assert info["outcome"] == "success"
