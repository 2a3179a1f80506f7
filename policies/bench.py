"""``cuas bench train``: environment ticks per second of training, gradient updates included.

5 allies vs 3 enemies (the ``default`` scenario with fixed counts), one core (torch with one
thread), the default ``TrainConfig`` except that updates start at once. Figures:

- ``train_ticks_per_s_inproc``: in-process link, observation from the tracker (the default);
- ``train_ticks_per_s_inproc_truth``: the same with truth observations (no tracker), to show
  what the estimator costs;
- ``train_ticks_per_s_mavlink`` and ``mavlink_over_inproc``: over the MAVLink link, when it is
  available in this build;
- ``update_ms``: one step-3 update (critic, and the actor every ``policy_delay``).
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import torch

from policies.learner import Buffer, Learner, TrainConfig, sample_batch, train
from sim_vehicles.config import UserError
from sim_vehicles.scenario import load_scenario


def scenario_5v3():
    sc = load_scenario("default")
    return dataclasses.replace(
        sc, name="5v3",
        allies=dataclasses.replace(sc.allies, count=(5, 5)),
        enemies=dataclasses.replace(sc.enemies, count=(3, 3)),
    )


def _ticks_per_s(link_kind: str, observation: str, trials: int) -> float:
    from policies.rollout import make_link

    sc = scenario_5v3()
    cfg = TrainConfig(link=link_kind, observation=observation, trials=trials, learning_starts=0, log_updates=0)
    link = make_link(link_kind, sc)
    try:
        r = train(cfg, None, link=link)
    finally:
        link.close()
    return r["ticks"] / r["wall_s"]


def _update_ms(n: int) -> float:
    cfg = TrainConfig()
    learner = Learner(cfg, torch.device("cpu"))
    rng = np.random.default_rng(0)
    b_h, b_a = Buffer(4096, 5), Buffer(4096, 5)
    for b in (b_h, b_a):
        m = 4096
        b.add(obs=rng.random((m, 5), dtype=np.float32), act=rng.random((m, 3), dtype=np.float32),
              rew=rng.random(m), rew_h=np.zeros(m), next_obs=rng.random((m, 5), dtype=np.float32), done=np.zeros(m))
    t0 = time.perf_counter()
    for _ in range(n):
        batch, human = sample_batch(rng, b_h, b_a, cfg.batch_size, cfg.advice)
        learner.update(batch, human)
    return (time.perf_counter() - t0) / n * 1e3


def run(quick: bool = False) -> dict:
    torch.set_num_threads(1)
    trials = 2 if quick else 8
    out: dict = {"train_trials": trials, "update_ms": _update_ms(50 if quick else 500)}
    out["train_ticks_per_s_inproc"] = _ticks_per_s("inproc", "tracks", trials)
    out["train_ticks_per_s_inproc_truth"] = _ticks_per_s("inproc", "truth", trials)
    try:
        out["train_ticks_per_s_mavlink"] = _ticks_per_s("mavlink", "tracks", trials)
        out["mavlink_over_inproc"] = out["train_ticks_per_s_mavlink"] / out["train_ticks_per_s_inproc"]
    except UserError as exc:
        out["train_ticks_per_s_mavlink"] = float("nan")
        out["mavlink_note"] = str(exc)
    return out
