"""The HITL training of the paper (Section III, steps 1-3) for the drone layer: the loop.

Read it like a CleanRL script: ``TrainConfig`` (``policies.train_config``) holds every knob,
``Learner`` (``policies.learner``) the networks and the update (step 3), and ``train`` is the
loop: trials over a ``Link``, each tick link -> tracker -> ``DecisionStack`` -> commands, the
per-drone samples routed to B_H or B_A by their source tag (step 2), epsilon-greedy with expert
advice (step 1), a gradient update every ``train_every`` ticks, metrics and checkpoints
(``policies.train_outputs``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from policies import update_kernel
from policies.demonstrations import load_demonstrations
from policies.drone import ACT_DIM, obs_dim
from policies.experts import ActorPolicy, load_expert
from policies.orders import plural
from policies.rollout import EpisodeHooks, LinkFactory, Observer, inproc_link, run_episode
from policies.samples import transitions
from policies.stack import DecisionStack
from policies.train_config import TrainConfig, config_from, trial_seed
from policies.train_outputs import (
    _finished_summary,
    _Progress,
    _read_checkpoint_for_resume,
    _trials_done_for_resume,
    _write_resume_trials,
)
from policies.training_run import TrainingRun
from sim_vehicles.errors import UserError
from sim_vehicles.scenario import Scenario, load_scenario


def prepare(cfg: TrainConfig, scenario: Scenario | None = None):
    """Everything that can fail on bad input, before anything is written; ``scenario``: the one
    the trials run (the live station's, from its link), else ``cfg.scenario`` loaded."""
    scenario = load_scenario(cfg.scenario) if scenario is None else scenario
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
    trials: int | None = None,
    progress: bool = False,
    link=None,
    make_link: LinkFactory = inproc_link,
) -> dict[str, Any]:
    """Run (or resume) a training; returns a summary. ``out=None`` writes nothing (tests, bench).
    The trials run on ``link``, or on a link that ``make_link`` builds for ``cfg.link``.

    ``resume``: continue the run in ``out`` from its ``last.pt`` with the configuration saved there
    (``cfg`` is ignored); ``trials`` (resume only) replaces its trials count, to extend the run (at
    least the trials already done; written back into ``last.pt`` and ``config.yaml``). A resumed run
    with no trial left to play returns at once (``trials_session`` 0: no link, no trial, no file written
    but a changed trials count).
    The summary's ``trials_session``/``ticks_session`` count this session's trials and ticks."""
    out_dir = Path(out) if out is not None else None
    ckpt, done = None, 0
    if trials is not None and not resume:
        raise ValueError("train(trials=...) extends a resumed run (resume=True); a fresh run takes cfg.trials")
    if resume:
        assert out_dir is not None
        ckpt = _read_checkpoint_for_resume(out_dir)
        done = _trials_done_for_resume(out_dir, ckpt)
        cfg = saved = config_from(ckpt["config"], f"{out_dir}/last.pt config")
        if trials is not None:
            if trials < done:
                raise UserError(
                    f"--trials {trials}: {out_dir} has played {plural(done, 'trial')} already "
                    f"(with --resume, --trials extends a run and cannot shorten it)"
                )
            cfg = config_from({**ckpt["config"], "trials": trials}, "--trials")
        if done >= cfg.trials:
            if cfg.trials != saved.trials:
                _write_resume_trials(out_dir, ckpt, cfg)
            return _finished_summary(ckpt)
    scenario, device, expert, demos = prepare(cfg)
    if out_dir is not None and not resume and out_dir.exists() and any(out_dir.iterdir()):
        raise UserError(f"--out {out_dir}: exists and is not empty (use --resume {out_dir} to continue it)")
    if resume and cfg.trials != saved.trials:
        _write_resume_trials(out_dir, ckpt, cfg)
    own_link = link is None
    link = make_link(cfg.link, cfg.scenario if cfg.link == "mavlink" else scenario) if link is None else link
    try:
        observer = Observer(cfg.observation, link, scenario)
        with update_kernel.blas_threads(cfg.threads):
            result = _loop(cfg, scenario, device, expert, demos, link, observer, out_dir, ckpt, progress)
    finally:
        if own_link:
            link.close()
    result["trials_session"] = result["trials"] - done
    return result


def _loop(cfg, scenario, device, expert, demos, link, observer, out_dir, ckpt, progress) -> dict[str, Any]:
    p = scenario.params
    run = TrainingRun(cfg, device, demos, out_dir, ckpt)
    ai = ActorPolicy(run.learner.actor, cfg.obs_velocity, name="learner")
    stack = DecisionStack(p, ai, tactic=cfg.tactic, expert=expert, obs_velocity=cfg.obs_velocity, require_link_up=False)
    grader = expert  # reward advice r_H comes from the same pseudo-human
    bar = _Progress(cfg.trials, run.start, progress)
    run.open_outputs()
    hooks = _Training(run, stack, observer, grader)
    try:
        for k in range(run.start, cfg.trials):
            eps = run.begin_trial(p.v_sr_max_m_s * p.dt_s)
            seed = trial_seed(cfg.seed, k)
            run_episode(link, stack, observer, seed, hooks=hooks)
            last = hooks.last.status
            row = run.trial_done(
                {
                    "seed": seed,
                    "outcome": last.outcome,
                    "ticks": hooks.ticks,
                    "team_return": round(hooks.team_return, 4),
                    "neutralized": last.neutralized,
                    "allies_lost": last.allies_lost,
                },
                last=k + 1 == cfg.trials,
            )
            bar.update(row["success_rate_20"], eps)
    finally:
        bar.close()
        run.close()
    out = run.summary()
    out["trials"] = cfg.trials
    return out


class _Training(EpisodeHooks):
    """Steps 1-3 on the episode loop (``policies.episode.run_episode``), trial after trial.

    Per tick t: ``explore`` draws step 1 for every drone (explore w.p. eps_k; then the expert
    w.p. phi_H, else noise); once tick t+1 is decided (``after_act``; its killed tracks are the
    stack's assessment), or is the trial's last (``end``), the per-drone transitions of tick t are
    graded (reward advice), routed to B_H or B_A by their source tag (step 2), and every
    ``train_every`` ticks a batch makes an update (step 3) (``TrainingRun.learn``). The random
    draws come in this order: exploration of t+1, grading of t, the batch.
    """

    def __init__(self, run: TrainingRun, stack: DecisionStack, observer: Observer, grader) -> None:
        self.run, self.stack, self.observer, self.grader = run, stack, observer, grader

    def begin(self, tick) -> None:
        self.n = len(tick.allies)
        self.prev = None  # (tick t, its decision) until tick t+1 closes its transitions
        self.team_return, self.ticks = 0.0, 0
        self.last = tick

    def explore(self, tick):
        return self.run.explore(self.n)

    def after_act(self, tick, tracks, actions, decision):
        if self.prev is not None:
            self._learn(tick, tracks, decision.killed_ids)
        self.prev = (tick, decision)
        return actions

    def after_step(self, tick) -> None:
        self.ticks += 1
        self.run.count_tick()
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
        cfg = self.run.cfg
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
            v_step_m=self.run.v_step,
            gamma=cfg.gamma,
        )
        self.run.learn(tr, self.grader)
