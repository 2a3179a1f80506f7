"""The HITL training of the paper (Section III, steps 1-3) for the drone layer: the loop.

Read it like a CleanRL script: ``TrainConfig`` (``policies.train_config``) holds every knob,
``Learner`` (``policies.learner``) the networks and the update (step 3), and ``train`` is the
loop: trials over a ``Link``, each tick link -> tracker -> ``DecisionStack`` -> commands, the
per-drone samples routed to B_H or B_A by their source tag (step 2), epsilon-greedy with expert
advice (step 1), a gradient update every ``train_every`` ticks, metrics and checkpoints
(``policies.train_outputs``).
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

from policies import update_kernel
from policies.buffers import Buffer, route, sample_batch
from policies.demonstrations import load_demonstrations
from policies.drone import ACT_DIM, obs_dim
from policies.experts import ActorPolicy, load_expert
from policies.learner import Learner
from policies.rollout import EpisodeHooks, LinkFactory, Observer, inproc_link, run_episode
from policies.samples import transitions
from policies.stack import DecisionStack
from policies.train_config import TrainConfig, config_from, epsilon, trial_seed
from policies.train_outputs import METRICS, _Progress, _read_checkpoint_for_resume, _save, _truncate_metrics
from sim_vehicles.config import to_mapping
from sim_vehicles.errors import UserError
from sim_vehicles.scenario import load_scenario

_NO_COMMANDS = np.zeros((0, 2))


def prepare(cfg: TrainConfig):
    """Everything that can fail on bad input, before anything is written."""
    scenario = load_scenario(cfg.scenario)
    if cfg.device.startswith("cuda") and not torch.cuda.is_available():
        raise UserError(f"--device {cfg.device}: CUDA is not available on this machine")
    try:
        device = torch.device(cfg.device)
    except RuntimeError:
        raise UserError(f"--device {cfg.device!r}: not a torch device") from None
    expert = load_expert(cfg.expert, scenario.params.v_sr_max_m_s, scenario.params.dt_s)
    demos = None
    if cfg.demonstrations:
        demos = load_demonstrations(cfg.demonstrations)
        if len(demos) and demos.obs.shape[1] != obs_dim(cfg.obs_velocity):
            raise UserError(
                f"{cfg.demonstrations}: observations of size {demos.obs.shape[1]}, this drone layer uses {obs_dim(cfg.obs_velocity)}"
            )
        if len(demos) and demos.action.shape[1] != ACT_DIM:
            raise UserError(
                f"{cfg.demonstrations}: actions of size {demos.action.shape[1]}, this drone layer uses {ACT_DIM}"
            )
    return scenario, device, expert, demos


# -- the loop ----------------------------------------------------------------------------------


def train(
    cfg: TrainConfig,
    out: str | Path | None,
    *,
    resume: bool = False,
    progress: bool = False,
    link=None,
    make_link: LinkFactory = inproc_link,
) -> dict[str, Any]:
    """Run (or resume) a training; returns a summary. ``out=None`` writes nothing (tests, bench).
    The trials run on ``link``, or on a link that ``make_link`` builds for ``cfg.link``."""
    out_dir = Path(out) if out is not None else None
    ckpt = None
    if resume:
        assert out_dir is not None
        ckpt = _read_checkpoint_for_resume(out_dir)
        cfg = config_from(ckpt["config"], f"{out_dir}/last.pt config")
    scenario, device, expert, demos = prepare(cfg)
    if out_dir is not None and not resume and out_dir.exists() and any(out_dir.iterdir()):
        raise UserError(f"--out {out_dir}: exists and is not empty (use --resume {out_dir} to continue it)")
    own_link = link is None
    link = make_link(cfg.link, cfg.scenario if cfg.link == "mavlink" else scenario) if link is None else link
    try:
        observer = Observer(cfg.observation, link, scenario)
        if out_dir is not None:
            (out_dir / "checkpoints").mkdir(parents=True, exist_ok=True)
            import yaml

            (out_dir / "config.yaml").write_text(yaml.safe_dump(to_mapping(cfg), sort_keys=False))
        with update_kernel.blas_threads(cfg.threads):
            return _loop(cfg, scenario, device, expert, demos, link, observer, out_dir, ckpt, progress)
    finally:
        if own_link:
            link.close()


def _loop(cfg, scenario, device, expert, demos, link, observer, out_dir, ckpt, progress) -> dict[str, Any]:
    # seeding
    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    p = scenario.params
    learner = Learner(cfg, device)
    n_obs = obs_dim(cfg.obs_velocity)
    b_h, b_a = Buffer(cfg.buffer_size, n_obs), Buffer(cfg.buffer_size, n_obs)
    start, ticks_total, history, update_log = 0, 0, [], []
    if ckpt is not None:
        try:
            learner.load(ckpt["learner"])
            b_h.load(ckpt["b_h"])
            b_a.load(ckpt["b_a"])
            rng.bit_generator.state = ckpt["numpy_rng"]
            torch.set_rng_state(ckpt["torch_rng"])
            start, ticks_total, history = ckpt["trials_done"], ckpt["ticks_total"], list(ckpt["history"])
            learner.updates = ckpt["updates"]
        except (KeyError, RuntimeError, TypeError, ValueError) as exc:
            raise UserError(
                f"--resume {out_dir}: last.pt is not a complete training checkpoint ({type(exc).__name__})"
            ) from None
        _truncate_metrics(out_dir, start)
    elif demos is not None and len(demos):
        b_h.add(
            obs=demos.obs,
            act=demos.action,
            rew=demos.reward,
            rew_h=np.zeros(len(demos)),
            next_obs=demos.next_obs,
            done=demos.done.astype(np.float32),
        )
        for _ in range(cfg.pretrain_updates):  # offline pre-training: every row from B_H
            batch, human = sample_batch(rng, b_h, b_a, cfg.batch_size, 1.0)
            learner.update(batch, human)

    ai = ActorPolicy(learner.actor, cfg.obs_velocity, name="learner")
    stack = DecisionStack(p, ai, tactic=cfg.tactic, expert=expert, obs_velocity=cfg.obs_velocity, require_link_up=False)
    grader = expert  # reward advice r_H comes from the same pseudo-human
    bar = _Progress(cfg.trials, start, progress)
    csv_file = jl_file = upd_file = None
    if out_dir is not None:
        new_csv = not (out_dir / "metrics.csv").exists()
        csv_file = open(out_dir / "metrics.csv", "a", newline="")
        writer = csv.writer(csv_file)
        if new_csv:
            writer.writerow(METRICS)
        jl_file = open(out_dir / "metrics.jsonl", "a")
        if start == 0 and cfg.log_updates:
            upd_file = open(out_dir / "updates.jsonl", "w")
    t0, c0 = time.perf_counter(), time.process_time()
    ticks_at_start = ticks_total  # a resumed run's earlier ticks are not this session's
    run = _Training(cfg, rng, learner, b_h, b_a, stack, observer, grader, p, ticks_total, update_log, upd_file)
    try:
        for k in range(start, cfg.trials):
            eps = epsilon(cfg, k)
            seed = trial_seed(cfg.seed, k)
            run.eps = eps
            run_episode(link, stack, observer, seed, hooks=run)
            last = run.last.status
            ticks_total, losses = run.ticks_total, run.losses
            history.append(last.outcome == "success")
            recent = history[-20:]
            row_out = {
                "trial": k + 1,
                "seed": seed,
                "outcome": last.outcome,
                "ticks": run.ticks,
                "team_return": round(run.team_return, 4),
                "neutralized": last.neutralized,
                "allies_lost": last.allies_lost,
                "epsilon": round(eps, 4),
                "b_h": len(b_h),
                "b_a": len(b_a),
                "updates": learner.updates,
                **{kk: (round(float(np.mean(v)), 6) if v else "") for kk, v in losses.items()},
                "success_rate_20": round(float(np.mean(recent)), 4),
                "ticks_total": ticks_total,
                "wall_s": round(time.perf_counter() - t0, 3),
            }
            if csv_file is not None:
                writer.writerow([row_out[m] for m in METRICS])
                csv_file.flush()
                jl_file.write(json.dumps(row_out) + "\n")
                jl_file.flush()
            bar.update(row_out["success_rate_20"], eps)
            if out_dir is not None and ((k + 1) % cfg.checkpoint_every == 0 or k + 1 == cfg.trials):
                _save(out_dir, cfg, learner, b_h, b_a, rng, k + 1, ticks_total, history)
    finally:
        bar.close()
        for f in (csv_file, jl_file, run.upd_file):
            if f is not None:
                f.close()
    wall = time.perf_counter() - t0
    return {
        "trials": cfg.trials,
        "updates": learner.updates,
        "ticks": ticks_total,
        "ticks_session": ticks_total - ticks_at_start,
        "wall_s": wall,
        "cpu_s": time.process_time() - c0,
        "success_rate_last_20": float(np.mean(history[-20:])) if history else 0.0,
        "success_rate_all": float(np.mean(history)) if history else 0.0,
        "update_log": update_log,
        "learner": learner,
    }


class _Training(EpisodeHooks):
    """Steps 1-3 on the episode loop (``policies.episode.run_episode``), trial after trial.

    Per tick t: ``explore`` draws step 1 for every drone (explore w.p. eps_k; then the expert
    w.p. phi_H, else noise); once tick t+1 is decided (``after_act``; its killed tracks are the
    stack's assessment), or is the trial's last (``end``), the per-drone transitions of tick t are
    graded (reward advice), routed to B_H or B_A by their source tag (step 2), and every
    ``train_every`` ticks a batch makes an update (step 3). The random draws come in this order:
    exploration of t+1, grading of t, the batch.
    """

    def __init__(
        self,
        cfg: TrainConfig,
        rng: np.random.Generator,
        learner: Learner,
        b_h: Buffer,
        b_a: Buffer,
        stack: DecisionStack,
        observer: Observer,
        grader,
        params,
        ticks_total: int,
        update_log: list,
        upd_file,
    ) -> None:
        self.cfg, self.rng, self.learner, self.b_h, self.b_a = cfg, rng, learner, b_h, b_a
        self.stack, self.observer, self.grader = stack, observer, grader
        self.ticks_total, self.update_log, self.upd_file = ticks_total, update_log, upd_file
        self.v_step = params.v_sr_max_m_s * params.dt_s
        self.noise_scale = np.array([cfg.noise_speed, cfg.noise_angle_rad])
        self.neg_r_h = np.float32(-cfg.r_h_scale)  # the array code's -r_h_scale * (float32 rows): a float32
        self.eps = cfg.eps_start

    def begin(self, tick) -> None:
        self.n = len(tick.allies)
        self.prev = None  # (tick t, its decision) until tick t+1 closes its transitions
        self.losses: dict[str, list[float]] = {"critic_loss": [], "actor_loss": [], "bc_loss": [], "q_filter_pass": []}
        self.team_return, self.ticks = 0.0, 0
        self.last = tick

    def explore(self, tick):
        rng, n = self.rng, self.n
        explore = rng.random(n) < self.eps
        by_expert = explore & (rng.random(n) < self.cfg.phi)
        noisy = explore & ~by_expert
        noise = np.zeros((n, 2))
        m = int(noisy.sum())
        if m:  # (a draw of none leaves the generator as it was)
            noise[noisy] = rng.normal(size=(m, 2)) * self.noise_scale
        return by_expert, noise

    def after_act(self, tick, tracks, actions, decision):
        if self.prev is not None:
            self._learn(tick, tracks, decision.killed_ids)
        self.prev = (tick, decision)
        return actions

    def after_step(self, tick) -> None:
        self.ticks += 1
        self.ticks_total += 1
        self.team_return += tick.status.team_reward
        self.last = tick

    def end(self, tick) -> None:
        if self.prev is None:
            return
        tracks = self.observer(tick)
        killed_ids = self.stack._assess(tick.status.neutralized)
        self._learn(tick, self.stack.live_tracks(tracks), killed_ids)

    def _learn(self, nxt, tracks2, killed_ids) -> None:
        """The transitions of the previous tick into the buffers (step 2), an update when due (step 3)."""
        cfg, rng, b_h, b_a = self.cfg, self.rng, self.b_h, self.b_a
        tick, dec = self.prev
        tr = transitions(
            dec,
            tick.status.neutralized,
            nxt,
            tracks2,
            killed_ids,
            obs_velocity=cfg.obs_velocity,
            reward=cfg.reward,
            kill_bonus=cfg.kill_bonus,
            v_step_m=self.v_step,
        )
        if len(tr):
            graded = rng.random(len(tr)) < cfg.grade
            cmd_h = _NO_COMMANDS
            if self.grader is not None and graded.any():  # reward advice r_H: the expert's commands
                cmd_h = np.ascontiguousarray(
                    self.grader.act(tr.rel_m[graded], tr.target_vel_m_s[graded]), dtype=float
                ).reshape(-1, 2)
            # compiled: r_H from those, and the samples into B_H or B_A by their source
            route(graded, cmd_h, self.neg_r_h, tr, b_h, b_a)
        if self.ticks_total % cfg.train_every == 0 and len(b_h) + len(b_a) >= max(cfg.learning_starts, 1):
            batch, human_rows = sample_batch(rng, b_h, b_a, cfg.batch_size, cfg.advice)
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
