"""``cuas bench train``: environment ticks per second of training, gradient updates included.

5 allies vs 3 enemies (the ``default`` scenario with fixed counts, from a temporary YAML), one core (torch and
the BLAS libraries on one thread), the default ``TrainConfig`` except that updates start at once
(the update is the compiled pass of ``policies.update_kernel``, the default on a CPU). Each
training is timed on a link that a training of one trial warmed up (the kernels' loading, once per
process, is not a per-tick cost). Figures:

- ``train_ticks_per_s_inproc``: in-process link, observation from the tracker (the default); the
  median of three runs of the same training (``_min`` and ``_max``: the other two);
- ``train_ticks_per_s_inproc_truth``: the same with truth observations (no tracker), to show
  what the estimator costs;
- ``train_ticks_per_s_mavlink`` and ``mavlink_over_inproc``: over the MAVLink link, when it is
  available in this build;
- ``train_ticks_per_s_inproc_16x512``: in-process with tracks, one update of 512 rows every 16
  ticks instead of 128 rows every 4 (the same rows per tick; ``--train-every 16 --batch-size
  512``: ``docs/results/learning/fewer-updates/`` has what it learns);
- ``train_ticks_per_s_inproc_no_updates``: the same loop without any update (its samples
  collected, none learned from): what the environment, the tracker and the decision stack
  alone allow;
- ``update_ms``: one step-3 update (critic, and the actor every ``policy_delay``), with the
  batch's sampling; ``update_ms_torch``: the same through torch's autograd and Adam
  (``--no-compiled-update``);
- ``*_per_cpu_s_*``: the same ticks per CPU second of this process (what one free core would do
  when the machine is shared; for MAVLink the swarm process's CPU is not included).
"""

from __future__ import annotations

import dataclasses
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from policies import update_kernel
from policies.buffers import Buffer, sample_batch
from policies.learner import Learner
from policies.rollout import LinkFactory, inproc_link
from policies.train_config import TrainConfig
from policies.training import train
from sim_vehicles.errors import UserError

BENCH_YAML = """
description: 5 allies vs 3 enemies, otherwise the default scenario (bench train)
allies: {count: [5, 5], spawn_radius_m: [0.0, 300.0]}
enemies: {count: [3, 3], spawn_distance_m: [1500.0, 2500.0], speed_m_s: [3.0, 6.0],
          payload_probs: [0.1, 0.2, 0.3, 0.4], gcs_controlled_prob: 0.5, plan: direct}
"""


def _ticks_per_s(
    make_link: LinkFactory, path: str, link_kind: str, observation: str, trials: int, repeats: int = 1, **knobs
) -> tuple[float, float, list[float]]:
    """(ticks per wall second, ticks per CPU second of this process, every repeat's ticks per wall
    second) of a short training, on a link warmed up by a training of one trial first: the first
    trial of a process (and of a swarm process) loads the compiled kernels, about 0.3 s that a
    training pays once, not per tick. With ``repeats`` the same training is run that many times
    and the median run is reported (a shared machine's slow moments move single runs by 10-20 %)."""
    knobs.setdefault("learning_starts", 0)
    cfg = TrainConfig(scenario=path, link=link_kind, observation=observation, trials=trials, log_updates=0, **knobs)
    link = make_link(link_kind, path)
    try:
        train(dataclasses.replace(cfg, trials=1, seed=cfg.seed + 1), None, link=link)
        runs = [train(cfg, None, link=link) for _ in range(repeats)]
    finally:
        link.close()
    rates = [r["ticks"] / r["wall_s"] for r in runs]
    r = runs[sorted(range(len(runs)), key=rates.__getitem__)[len(runs) // 2]]
    return r["ticks"] / r["wall_s"], r["ticks"] / max(r["cpu_s"], 1e-9), rates


def _update_ms(n: int, compiled: bool = True) -> float:
    cfg = TrainConfig(compiled_update=compiled)
    learner = Learner(cfg, torch.device("cpu"))
    rng = np.random.default_rng(0)
    b_h, b_a = Buffer(4096, 5), Buffer(4096, 5)
    for b in (b_h, b_a):
        m = 4096
        b.add(
            obs=rng.random((m, 5), dtype=np.float32),
            act=rng.random((m, 3), dtype=np.float32),
            rew=rng.random(m),
            rew_h=np.zeros(m),
            next_obs=rng.random((m, 5), dtype=np.float32),
            done=np.zeros(m),
        )
    with update_kernel.blas_threads(cfg.threads):
        for _ in range(20):  # the first calls load the compiled pass (once per process)
            learner.update(*sample_batch(rng, b_h, b_a, cfg.batch_size, cfg.advice))
        t0 = time.perf_counter()
        for _ in range(n):
            batch, human = sample_batch(rng, b_h, b_a, cfg.batch_size, cfg.advice)
            learner.update(batch, human)
        return (time.perf_counter() - t0) / n * 1e3


def run(quick: bool = False, make_link: LinkFactory = inproc_link) -> dict:
    """The figures; the MAVLink ones when ``make_link`` (the ground station's) builds that link."""
    torch.set_num_threads(1)
    trials = 2 if quick else 8
    tmp = Path(tempfile.mkdtemp(prefix="cuas", dir="/tmp"))  # short: the path travels in a clock message
    path = str(tmp / "5v3.yaml")
    (tmp / "5v3.yaml").write_text(BENCH_YAML)
    try:
        out: dict = {
            "train_trials": trials,
            "update_ms": _update_ms(50 if quick else 500),
            "update_ms_torch": _update_ms(50 if quick else 200, compiled=False),
        }
        rate, cpu, runs = _ticks_per_s(make_link, path, "inproc", "tracks", trials, repeats=1 if quick else 3)
        out["train_ticks_per_s_inproc"], out["train_ticks_per_cpu_s_inproc"] = rate, cpu
        out["train_ticks_per_s_inproc_min"], out["train_ticks_per_s_inproc_max"] = min(runs), max(runs)
        out["train_ticks_per_s_inproc_truth"], out["train_ticks_per_cpu_s_inproc_truth"], _ = _ticks_per_s(
            make_link, path, "inproc", "truth", trials
        )
        out["train_ticks_per_s_inproc_16x512"], _, _ = _ticks_per_s(
            make_link, path, "inproc", "tracks", trials, train_every=16, batch_size=512
        )
        out["train_ticks_per_s_inproc_no_updates"], _, _ = _ticks_per_s(
            make_link, path, "inproc", "tracks", trials, learning_starts=10**12
        )
        try:
            out["train_ticks_per_s_mavlink"], out["train_ticks_per_cpu_s_mavlink_gcs"], _ = _ticks_per_s(
                make_link, path, "mavlink", "tracks", trials
            )
            out["mavlink_over_inproc"] = out["train_ticks_per_s_mavlink"] / out["train_ticks_per_s_inproc"]
        except UserError as exc:
            out["train_ticks_per_s_mavlink"] = float("nan")
            out["mavlink_note"] = str(exc)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return out
