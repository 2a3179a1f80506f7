"""One HITL training's state and its run directory, whatever loop feeds it.

``TrainingRun`` holds what the paper's three steps (Section III) keep between ticks and trials:
the learner (step 3), the buffers B_H and B_A (step 2), the random generator of the exploration
draws (step 1), the counters, and the run directory (``config.yaml``, the metrics files, the
checkpoints; ``policies.train_outputs``). Two loops feed it: ``cuas train``
(``policies.training``: the pseudo-human is the only human) and the live ground station
(``cuas gcs --learn`` / ``cuas run --learn``: the operator at the console, or an operator script,
is a human as well). Per tick a loop asks ``explore`` for step 1's draws, hands the tick's
transitions to ``learn`` (the reward advice, the routing by source tag, an update when due), and
per trial ``trial_done`` writes the metrics row and the checkpoints.
"""

from __future__ import annotations

import csv
import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from policies.buffers import Buffer, route, sample_batch
from policies.drone import obs_dim
from policies.learner import Learner
from policies.samples import Transitions
from policies.supervision import is_human
from policies.train_config import TrainConfig, epsilon
from policies.train_outputs import METRICS, _save, _truncate_metrics
from sim_vehicles.config import to_mapping
from sim_vehicles.errors import UserError

_NO_COMMANDS = np.zeros((0, 2))
LOSSES = ("critic_loss", "actor_loss", "bc_loss", "q_filter_pass")


class TrainingRun:
    """The learner, B_H and B_A, the exploration draws and the counters of one training.

    ``ckpt``: a checkpoint to continue (``last.pt``: networks, optimizers, buffers, generators,
    counters), else a fresh run; ``demos``: demonstrations loaded into B_H and pre-trained on
    (``pretrain_updates``) when the run is fresh, with the operator's reward advice (+1|-1 in the
    file) as r_H = ``r_h_scale`` x that, as ``learn`` gives it live. ``out_dir`` None writes nothing.
    """

    def __init__(self, cfg: TrainConfig, device: torch.device, demos, out_dir: Path | None, ckpt=None) -> None:
        torch.set_num_threads(cfg.threads)
        torch.manual_seed(cfg.seed)
        self.cfg = cfg
        self.out_dir = out_dir
        self.rng = rng = np.random.default_rng(cfg.seed)
        self.learner = learner = Learner(cfg, device)
        n_obs = obs_dim(cfg.obs_velocity)
        self.b_h, self.b_a = b_h, b_a = Buffer(cfg.buffer_size, n_obs), Buffer(cfg.buffer_size, n_obs)
        self.start, self.ticks_total, self.history = 0, 0, []
        self.update_log: list[dict] = []
        if ckpt is not None:
            try:
                learner.load(ckpt["learner"])
                b_h.load(ckpt["b_h"])
                b_a.load(ckpt["b_a"])
                rng.bit_generator.state = ckpt["numpy_rng"]
                torch.set_rng_state(ckpt["torch_rng"])
                self.start, self.ticks_total = ckpt["trials_done"], ckpt["ticks_total"]
                self.history = list(ckpt["history"])
                learner.updates = ckpt["updates"]
            except (KeyError, RuntimeError, TypeError, ValueError) as exc:
                raise UserError(
                    f"--resume {out_dir}: last.pt is not a complete training checkpoint ({type(exc).__name__})"
                ) from None
            if out_dir is not None:
                _truncate_metrics(out_dir, self.start)
        elif demos is not None and len(demos):
            b_h.add(
                obs=demos.obs,
                act=demos.action,
                rew=demos.reward,
                rew_h=cfg.r_h_scale * demos.reward_h,  # the operator's +1|-1 (the store's), scaled as live
                next_obs=demos.next_obs,
                done=demos.done.astype(np.float32),
            )
            for _ in range(cfg.pretrain_updates):  # offline pre-training: every row from B_H
                batch, human = sample_batch(rng, b_h, b_a, cfg.batch_size, 1.0)
                learner.update(batch, human)
        self.trials_done = self.start
        self.ticks_at_start = self.ticks_total  # a resumed run's earlier ticks are not this session's
        self.v_step = 10.0
        self.noise_scale = np.array([cfg.noise_speed, cfg.noise_angle_rad])
        self.neg_r_h = np.float32(-cfg.r_h_scale)  # the array code's -r_h_scale * (float32 rows): a float32
        self.eps = cfg.eps_start
        self.losses: dict[str, list[float]] = {k: [] for k in LOSSES}
        self.csv_file = self.jl_file = self.upd_file = None
        self.t0, self.c0 = time.perf_counter(), time.process_time()

    # -- the run directory ----------------------------------------------------------------------

    def open_outputs(self) -> None:
        """``config.yaml``, the metrics files (appended on resume) and ``updates.jsonl``."""
        out = self.out_dir
        if out is None:
            return
        (out / "checkpoints").mkdir(parents=True, exist_ok=True)
        # deferred: yaml only when a run directory is written
        import yaml

        (out / "config.yaml").write_text(yaml.safe_dump(to_mapping(self.cfg), sort_keys=False))
        new_csv = not (out / "metrics.csv").exists()
        self.csv_file = open(out / "metrics.csv", "a", newline="")
        self.writer = csv.writer(self.csv_file)
        if new_csv:
            self.writer.writerow(METRICS)
        self.jl_file = open(out / "metrics.jsonl", "a")
        if self.start == 0 and self.cfg.log_updates:
            self.upd_file = open(out / "updates.jsonl", "w")

    def close(self) -> None:
        for f in (self.csv_file, self.jl_file, self.upd_file):
            if f is not None:
                f.close()
        self.csv_file = self.jl_file = self.upd_file = None

    # -- per trial --------------------------------------------------------------------------------

    def begin_trial(self, v_step_m: float) -> float:
        """A trial begins: its epsilon_k (returned), fresh loss lists; ``v_step_m`` = v_max dt."""
        self.eps = epsilon(self.cfg, self.trials_done)
        self.v_step = v_step_m
        self.losses = {k: [] for k in LOSSES}
        return self.eps

    def trial_done(self, row: dict[str, Any], *, last: bool = False, resumable_every_trial: bool = False) -> dict:
        """The metrics row of the trial just played (``row``: its trial, seed, outcome, ticks, ...;
        the learner's columns are added here), then the checkpoints: ``last.pt`` and the numbered
        one every ``checkpoint_every`` trials or when ``last``; with ``resumable_every_trial``,
        ``last.pt`` after the other trials too (the live station: a crash loses one trial at most)."""
        self.trials_done += 1
        self.history.append(row["outcome"] == "success")
        row = {
            "trial": self.trials_done,
            **row,
            "epsilon": round(self.eps, 4),
            "b_h": len(self.b_h),
            "b_a": len(self.b_a),
            "updates": self.learner.updates,
            **{k: (round(float(np.mean(v)), 6) if v else "") for k, v in self.losses.items()},
            "success_rate_20": round(float(np.mean(self.history[-20:])), 4),
            "ticks_total": self.ticks_total,
            "wall_s": round(time.perf_counter() - self.t0, 3),
        }
        if self.csv_file is not None:
            self.writer.writerow([row.get(m, "") for m in METRICS])
            self.csv_file.flush()
            self.jl_file.write(json.dumps(row) + "\n")
            self.jl_file.flush()
        if self.out_dir is not None:
            if self.trials_done % self.cfg.checkpoint_every == 0 or last:
                self.save()
            elif resumable_every_trial:
                self.save(numbered=False)
        return row

    def save(self, *, numbered: bool = True) -> None:
        _save(
            self.out_dir,
            self.cfg,
            self.learner,
            self.b_h,
            self.b_a,
            self.rng,
            self.trials_done,
            self.ticks_total,
            self.history,
            numbered=numbered,
        )

    # -- per tick: steps 1, 2 and 3 ---------------------------------------------------------------

    def explore(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """Step 1 for ``n`` drones: which explore (w.p. epsilon_k), of those which the expert flies
        (w.p. phi_H); the Gaussian noise w^en of the others."""
        rng = self.rng
        explore = rng.random(n) < self.eps
        by_expert = explore & (rng.random(n) < self.cfg.phi)
        noisy = explore & ~by_expert
        noise = np.zeros((n, 2))
        m = int(noisy.sum())
        if m:  # (a draw of none leaves the generator as it was)
            noise[noisy] = rng.normal(size=(m, 2)) * self.noise_scale
        return by_expert, noise

    def count_tick(self) -> None:
        self.ticks_total += 1

    def learn(self, tr: Transitions, grader, reward_h: np.ndarray | None = None) -> None:
        """Step 2 for a tick's transitions ``tr``: reward advice r_H, then every sample into B_H or
        B_A by its source tag; step 3: an update every ``train_every`` ticks.

        r_H: where ``reward_h`` (M,) is nonzero (the operator's ``reward D +1|-1``, one value per
        row of ``tr``) it is ``r_h_scale * reward_h``; the other rows the pseudo-human ``grader``
        grades with probability ``reward_advice``: ``-r_h_scale |u - u_H|^2`` (``route``)."""
        cfg, rng, b_h, b_a = self.cfg, self.rng, self.b_h, self.b_a
        if len(tr):
            graded = rng.random(len(tr)) < cfg.grade
            given = None
            if reward_h is not None and np.any(reward_h):
                given = np.asarray(reward_h, dtype=float) != 0
                graded &= ~given
            cmd_h = _NO_COMMANDS
            if grader is not None and graded.any():  # reward advice r_H: the expert's commands
                cmd_h = np.ascontiguousarray(grader.act(tr.rel_m[graded], tr.target_vel_m_s[graded]), dtype=float)
                cmd_h = cmd_h.reshape(-1, 2)
            if given is None:  # compiled: r_H from those, and the samples into B_H or B_A by their source
                route(graded, cmd_h, self.neg_r_h, tr, b_h, b_a)
            else:
                keep = ~given
                route(graded[keep], cmd_h, self.neg_r_h, tr.select(keep), b_h, b_a)
                self._add_advised(tr, given, np.float32(cfg.r_h_scale) * np.asarray(reward_h, dtype=np.float32))
        if self.ticks_total % cfg.train_every == 0 and len(b_h) + len(b_a) >= max(cfg.learning_starts, 1):
            self.update()

    def _add_advised(self, tr: Transitions, rows: np.ndarray, rew_h: np.ndarray) -> None:
        """The rows ``rows`` of ``tr`` with the operator's r_H, into B_H or B_A by their source."""
        human = is_human(tr.source)
        fields = (tr.obs, tr.act, tr.rew, rew_h, tr.next_obs, tr.done.astype(np.float32))
        f32 = [np.ascontiguousarray(x, dtype=np.float32) for x in fields]
        self.b_h.add_selected(rows & human, *f32)
        self.b_a.add_selected(rows & ~human, *f32)

    def update(self) -> dict[str, float]:
        """Step 3: a batch (each row from B_H w.p. ``advice``) and one update."""
        cfg = self.cfg
        batch, human_rows = sample_batch(self.rng, self.b_h, self.b_a, cfg.batch_size, cfg.advice)
        self.last_batch = (batch, human_rows)
        res = self.learner.update(batch, human_rows)
        for kk in self.losses:
            if kk in res and not math.isnan(res[kk]):
                self.losses[kk].append(res[kk])
        if len(self.update_log) < cfg.log_updates:
            self.update_log.append(res)
            if self.upd_file is not None:
                self.upd_file.write(json.dumps(res) + "\n")
                if len(self.update_log) == cfg.log_updates:
                    self.upd_file.close()
                    self.upd_file = None
        return res

    def summary(self) -> dict[str, Any]:
        h = self.history
        return {
            "trials": self.trials_done,
            "updates": self.learner.updates,
            "ticks": self.ticks_total,
            "ticks_session": self.ticks_total - self.ticks_at_start,
            "wall_s": time.perf_counter() - self.t0,
            "cpu_s": time.process_time() - self.c0,
            "success_rate_last_20": float(np.mean(h[-20:])) if h else 0.0,
            "success_rate_all": float(np.mean(h)) if h else 0.0,
            "update_log": self.update_log,
            "learner": self.learner,
        }
