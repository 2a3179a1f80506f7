"""The HITL training of the tactics layer (the paper's three steps, at the layer above the drones).

Read it like the drone layer's ``policies.training``: ``TacticsConfig`` holds every knob,
``TacticsLearner`` the pair scorer, its target copy, the two buffers and the update, and
``train_tactics`` the loop: trials over a ``Link``, each tick link -> tracker -> ``DecisionStack``
whose tactics layer is a ``LearnedTactic``; the drone layer is fixed (the analytical interceptor,
or a drone-layer checkpoint).

- **Step 1, exploration with advice.** At each decision (every ``decide_every`` ticks, or when a
  drone's target is gone) the tactic takes, with probability ``advice`` (phi_H), the pseudo-human's
  assignment: the ``threat`` tactic's (``expert: threat``), or the orders of the track-watching
  operator (``expert: watch-operator``, ``policies.watch_operator``: its ``assign`` orders for the
  drones it sends, the learned choice for the others); else, with probability epsilon (decaying
  from ``eps_start`` to ``eps_end`` over ``eps_decay_trials``), every drone a uniformly random
  track; else the greedy assignment of the scores.
- **Step 2, two buffers.** A decision gives one sample per drone with a target: (its pair
  features with every track, the track it took, the reward until the next decision, the next
  decision's features, done). An advised drone's sample goes to B_H, the others to B_A.
- **Step 3, the update.** The pair score is a Q-value: Q(s_i, j) is the score of drone i taking
  track j. Each update draws ``batch_size`` rows, ``bh_fraction`` of them from B_H, and minimises

      Huber(Q(s_i, a_i) - (r + gamma^(k / decide_every) (1 - done) max_j' Q_target(s'_i, j')))
      + beta * CE(softmax_j Q(s_i, j), a_i)      (the advised rows only: behaviour cloning)

  with a Polyak-averaged target network (``tau``). Reward advice adds r_H to one drone's sample:
  the operator's ``reward D +1|-1`` live (``r_h_scale`` x the sign, on the decision it was given
  in), or, with probability ``reward_advice`` per sample, the pseudo-human's grade (+``r_h_scale``
  where the drone took the track ``threat`` gives it, -``r_h_scale`` where not); the sample stays
  in the buffer of whoever chose its track. The reward of a decision is the layer's
  outcome over the ticks until the next one, shared by the team: ``kill_reward`` per enemy
  neutralized, ``success_reward`` or ``defeat_reward`` when the trial ends so, ``tick_cost`` per tick,
  each tick discounted by gamma^(1 / decide_every) (k ticks until the next decision). The trial's
  end is terminal, a time-out too (the layer's task is to finish within it).

Outputs in the run directory, as the drone layer's: ``config.yaml``, ``metrics.jsonl`` (a row per
trial), ``checkpoints/trial_NNNNNN.pt`` every ``checkpoint_every`` trials (and trial 0's, untrained), ``tactics.pt`` (the
last), and ``last.pt`` after every trial (scorer, target, optimiser, buffers, generators): a run
killed at any moment resumes from its last finished trial (``resume=True``) and plays the same
trials as one that was never stopped.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from policies import checkpoint
from policies.evaluate import load_drone_policy
from policies.rollout import EpisodeHooks, LinkFactory, Observer, inproc_link, run_episode
from policies.stack import DecisionStack
from policies.supervision import NO_TARGET, Supervisor
from policies.tactics import Tactic
from policies.tactics_net import N_FEATURES, PAIR_FEATURES, LearnedTactic, PairScorer, save_tactics
from policies.train_config import trial_seed
from policies.train_outputs import _Progress
from policies.watch_operator import WATCH_OPERATOR, WatchOperator
from sim_vehicles.config import from_mapping, to_mapping
from sim_vehicles.errors import UserError
from sim_vehicles.scenario import Scenario, load_scenario

EXPERTS = ("threat", WATCH_OPERATOR)
PAIR_RANGE = PAIR_FEATURES.index("range")


@dataclass(frozen=True, kw_only=True)
class TacticsConfig:
    """Every knob of a tactics-layer training (``cuas train --layer tactics``)."""

    scenario: str = "decoy-family"
    mix: tuple[str, ...] = ()
    """More scenarios flown in turn with ``scenario``: trial k flies the (k mod (1 + len(mix)))-th
    (``saturation``: more enemies than drones, the overloaded attack's choice at a small scale)."""
    trials: int = field(default=300, metadata={"range": (1, None)})
    seed: int = 0
    link: str = "inproc"
    observation: str = "tracks"
    drone_policy: str = "heuristic"
    """The fixed drone layer: ``heuristic`` or a drone-layer checkpoint."""
    expert: str = "threat"
    """The pseudo-human: ``threat`` (the hand-written assignment) or ``watch-operator``."""
    advice: float = field(default=0.2, metadata={"range": (0.0, 1.0)})
    """phi_H: the probability that a decision is the pseudo-human's."""
    eps_start: float = field(default=1.0, metadata={"range": (0.0, 1.0)})
    eps_end: float = field(default=0.05, metadata={"range": (0.0, 1.0)})
    eps_decay_trials: int = field(default=100, metadata={"range": (1, None)})
    decide_every: int = field(default=5, metadata={"range": (1, None)})
    """Ticks between the layer's decisions (it decides at once when a drone's target is gone)."""
    gamma: float = field(default=0.97, metadata={"range": (0.0, 1.0)})
    """Discount per decision."""
    beta: float = field(default=5.0, metadata={"range": (0.0, None)})
    """Weight of the behaviour-cloning term on the advised rows. With the watch-operator's advice
    (20 %, 150 trials, 40 held-out decoy-family trials, seeds 0 and 1) beta 1 and lr 1e-3 won
    57-85 %, beta 5 with lr 1e-3 or beta 1 with lr 3e-4 (seed 0) 72-75 %, beta 5 with lr 3e-4 90-92 %."""
    lr: float = field(default=3e-4, metadata={"range": (0.0, None)})
    """Adam's learning rate."""
    scorer_width: int = field(default=64, metadata={"range": (1, None)})
    """Units of the pair scorer's two hidden layers."""
    batch_size: int = field(default=64, metadata={"range": (1, None)})
    bh_fraction: float = field(default=0.5, metadata={"range": (0.0, 1.0)})
    """Share of a batch drawn from B_H (while it has rows)."""
    buffer_size: int = field(default=20_000, metadata={"range": (1, None)})
    k_max: int = field(default=8, metadata={"range": (1, None)})
    """Tracks kept per sample (the one taken and the nearest others)."""
    learning_starts: int = field(default=200, metadata={"range": (0, None)})
    updates_per_decision: int = field(default=1, metadata={"range": (0, None)})
    """Gradient updates after each decision."""
    tau: float = field(default=0.01, metadata={"range": (0.0, 1.0)})
    kill_reward: float = 1.0
    """Reward per enemy neutralized (shared by the team's samples of the decision)."""
    success_reward: float = 3.0
    """Reward when the trial ends in success."""
    defeat_reward: float = -5.0
    """Reward when the trial ends in defeat (an enemy reached the area)."""
    tick_cost: float = 0.002
    """Cost per tick (a quick end is better)."""
    reward_advice: float = field(default=0.0, metadata={"range": (0.0, 1.0)})
    """Probability that the ``threat`` pseudo-human grades a drone's sample with r_H (headless)."""
    r_h_scale: float = field(default=0.25, metadata={"range": (0.0, None)})
    """r_H = r_h_scale x (+1|-1): the operator's ``reward D +1|-1`` (live) and the pseudo-human's grade."""
    checkpoint_every: int = field(default=50, metadata={"range": (1, None)})
    threads: int = field(default=1, metadata={"range": (1, 256)})
    """torch CPU threads (a network this small is fastest on one)."""

    def validate(self, where: str = "") -> None:
        p = f"{where}." if where else ""
        if self.expert not in EXPERTS:
            raise UserError(f"{p}expert {self.expert!r}: not one of {', '.join(EXPERTS)}")

    def epsilon(self, k: int) -> float:
        f = min(1.0, k / self.eps_decay_trials)
        return self.eps_start + f * (self.eps_end - self.eps_start)


def tactics_config(data: dict[str, Any], where: str = "config") -> TacticsConfig:
    return from_mapping(TacticsConfig, data, where)


# -- the buffers and the update -----------------------------------------------------------------


class PairBuffer:
    """A ring of per-drone samples, each padded to ``k_max`` tracks (numpy arrays: a batch is an index).

    A sample with more tracks keeps the one taken and the ``k_max - 1`` nearest others
    (``fit``): a drone's choice among more than ``k_max`` tracks is learned on its nearest ones."""

    FIELDS = ("x", "m", "a", "r", "x2", "m2", "done", "steps")

    def __init__(self, size: int, k_max: int) -> None:
        self.size, self.k_max, self.n, self.next = size, k_max, 0, 0
        self.x = np.zeros((size, k_max, N_FEATURES), dtype=np.float32)
        self.m = np.zeros((size, k_max), dtype=bool)
        self.a = np.zeros(size, dtype=np.int64)
        self.r = np.zeros(size, dtype=np.float32)
        self.x2 = np.zeros((size, k_max, N_FEATURES), dtype=np.float32)
        self.m2 = np.zeros((size, k_max), dtype=bool)
        self.done = np.zeros(size, dtype=np.float32)
        self.steps = np.zeros(size, dtype=np.float32)

    def __len__(self) -> int:
        return self.n

    def fit(self, f: np.ndarray, keep: int = -1) -> tuple[np.ndarray, np.ndarray, int]:
        """(k_max, F) features, mask, and the new index of row ``keep`` (-1: none)."""
        out, m = np.zeros((self.k_max, N_FEATURES), dtype=np.float32), np.zeros(self.k_max, dtype=bool)
        k = f.shape[0]
        idx = np.arange(k)
        if k > self.k_max:
            order = np.argsort(f[:, PAIR_RANGE], kind="stable")
            if keep >= 0:
                order = np.concatenate(([keep], order[order != keep]))
            idx = order[: self.k_max]
        out[: idx.size], m[: idx.size] = f[idx], True
        return out, m, (int(np.flatnonzero(idx == keep)[0]) if keep >= 0 else -1)

    def add(self, feats, action, reward, feats2, done, steps) -> None:
        i = self.next
        self.x[i], self.m[i], self.a[i] = self.fit(feats, action)
        self.x2[i], self.m2[i], _ = self.fit(feats2)
        self.r[i], self.done[i], self.steps[i] = reward, float(done), float(steps)
        self.next = (i + 1) % self.size
        self.n = min(self.n + 1, self.size)

    def batch(self, idx: np.ndarray) -> dict[str, torch.Tensor]:
        return {f: torch.from_numpy(getattr(self, f)[idx]) for f in self.FIELDS}

    def state(self) -> dict:
        keep = slice(0, self.n)
        return {"size": self.size, "k_max": self.k_max, "n": self.n, "next": self.next,
                **{f: getattr(self, f)[keep].copy() for f in self.FIELDS}}  # fmt: skip

    @staticmethod
    def of(state: dict) -> PairBuffer:
        b = PairBuffer(state["size"], state["k_max"])
        b.n, b.next = state["n"], state["next"]
        for f in PairBuffer.FIELDS:
            getattr(b, f)[: b.n] = state[f]
        return b


def tactics_loss(
    scorer: PairScorer, target: PairScorer, b: dict[str, torch.Tensor], advised: torch.Tensor, cfg: TacticsConfig
) -> tuple[torch.Tensor, dict[str, float]]:
    """The step-3 loss of the module's docstring on the batch ``b`` (``PairBuffer.batch``);
    ``advised`` (B,) bool marks the rows whose BC term counts."""
    q = scorer(b["x"]).masked_fill(~b["m"], -1e9)
    q_a = q.gather(1, b["a"][:, None]).squeeze(1)
    with torch.no_grad():
        has_next = b["m2"].any(dim=1)
        q2 = target(b["x2"]).masked_fill(~b["m2"], -1e9).max(dim=1).values
        q2 = torch.where(has_next, q2, torch.zeros_like(q2))
        y = b["r"] + cfg.gamma ** (b["steps"] / cfg.decide_every) * (1.0 - b["done"]) * q2
    td = F.smooth_l1_loss(q_a, y)
    bc = F.cross_entropy(q[advised], b["a"][advised]) if bool(advised.any()) else torch.zeros(())
    loss = td + cfg.beta * bc
    return loss, {"td_loss": float(td.detach()), "bc_loss": float(bc.detach())}


class TacticsLearner:
    """The scorer, its target, the optimiser and B_H / B_A."""

    def __init__(self, cfg: TacticsConfig, state: dict | None = None) -> None:
        self.cfg = cfg
        self.scorer, self.target = PairScorer(cfg.scorer_width), PairScorer(cfg.scorer_width)
        self.opt = torch.optim.Adam(self.scorer.parameters(), lr=cfg.lr)
        self.b_h, self.b_a = PairBuffer(cfg.buffer_size, cfg.k_max), PairBuffer(cfg.buffer_size, cfg.k_max)
        self.rng = np.random.default_rng(cfg.seed)
        self.updates = 0
        if state is None:
            self.target.load_state_dict(self.scorer.state_dict())
        else:
            self.scorer.load_state_dict(state["scorer"])
            self.target.load_state_dict(state["target"])
            self.opt.load_state_dict(state["opt"])
            self.b_h, self.b_a = PairBuffer.of(state["b_h"]), PairBuffer.of(state["b_a"])
            self.rng.bit_generator.state = state["rng"]
            self.updates = state["updates"]

    def state(self) -> dict:
        return {
            "scorer": self.scorer.state_dict(),
            "target": self.target.state_dict(),
            "opt": self.opt.state_dict(),
            "b_h": self.b_h.state(),
            "b_a": self.b_a.state(),
            "rng": self.rng.bit_generator.state,
            "updates": self.updates,
        }

    def update(self) -> dict[str, float] | None:
        cfg = self.cfg
        if len(self.b_h) + len(self.b_a) < max(cfg.learning_starts, 1):
            return None
        n_h = min(len(self.b_h), round(cfg.batch_size * cfg.bh_fraction)) if len(self.b_a) else cfg.batch_size
        n_h = min(n_h, len(self.b_h))
        n_a = min(cfg.batch_size - n_h, len(self.b_a))
        bh = self.b_h.batch(self.rng.integers(0, len(self.b_h), size=n_h)) if n_h else None
        ba = self.b_a.batch(self.rng.integers(0, len(self.b_a), size=n_a)) if n_a else None
        parts = [x for x in (bh, ba) if x is not None]
        batch = {f: torch.cat([p[f] for p in parts]) for f in PairBuffer.FIELDS}
        advised = torch.tensor([True] * n_h + [False] * n_a)
        self.scorer.train()
        loss, info = tactics_loss(self.scorer, self.target, batch, advised, cfg)
        self.opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(self.scorer.parameters(), 10.0)
        self.opt.step()
        with torch.no_grad():
            for p, t in zip(self.scorer.parameters(), self.target.parameters(), strict=True):
                t.mul_(1.0 - cfg.tau).add_(cfg.tau * p)
        self.scorer.eval()
        self.updates += 1
        return info


# -- the loop -----------------------------------------------------------------------------------


class _TacticsTraining(EpisodeHooks):
    """Steps 1-3 on the episode loop: the tactic's ``choose`` draws step 1 at each decision; the
    samples of a decision are closed at the next one (or at the trial's end).

    ``console``: the loop is a ground station's (``cuas gcs --learn DIR --layer tactics``): the
    operator's ``assign`` orders in its supervisor (``stack.supervisor``) outrank the layer, so
    the drones they name are advised (B_H) at every decision they stand; a drone the operator
    flies itself (``takeover``, ``goto``) gives no sample of this layer."""

    def __init__(self, learner: TacticsLearner, tactic: LearnedTactic, params, *, console: bool = False) -> None:
        self.learner, self.tactic, self.params, self.console = learner, tactic, params, console
        cfg = learner.cfg
        self.stack: DecisionStack | None = None  # the stack flying the tactic (set by the loop that runs it)
        self.expert_tactic = Tactic("threat", params.v_sr_max_m_s, params.p_ra_m, params.r_ra_m)
        self.operator = WatchOperator(params) if cfg.expert == WATCH_OPERATOR else None
        self.shadow = Supervisor()  # the operator's intent; followed only on an advised decision
        tactic.choose = self.choose
        self.eps = cfg.eps_start
        self.info = {"td_loss": float("nan"), "bc_loss": float("nan")}

    def begin(self, tick) -> None:
        self.pending = None  # (feats, rows, advised) of the last decision, its reward so far, its ticks
        self.reward, self.steps, self.ticks = 0.0, 0, 0
        self.reward_h = np.zeros(0)  # r_H per drone of the pending decision
        self.rewarded = 0
        self.neutralized = int(tick.status.neutralized)
        self.expert_tactic.reset()
        if self.operator is not None:
            self.operator.reset()
            self.shadow.clear(len(tick.allies))
        self.last = tick
        self.decisions = self.advised_decisions = 0

    def before_act(self, tick, tracks) -> None:
        if self.operator is not None:
            self.operator.apply(
                tick.status.tick, tick.t_s, tick.allies.pos_m, self.stack.live_tracks(tracks), self.shadow
            )

    def choose(self, feats: np.ndarray, ok: np.ndarray, greedy: np.ndarray, ally_pos_m, tracks) -> np.ndarray:
        cfg, rng = self.learner.cfg, self.learner.rng
        n, k = feats.shape[0], feats.shape[1]
        advised = np.zeros(n, dtype=bool)
        rows = greedy
        if k and rng.random() < self.eps:
            if rng.random() < cfg.advice:
                rows, advised = self._advice(ok, greedy, ally_pos_m, tracks)
            else:
                rows = np.where(ok, rng.integers(0, k, size=n), -1)
        grade = None  # the pseudo-human's reward advice on this decision
        if k and cfg.reward_advice > 0.0 and not self.console:
            graded = (rows >= 0) & (rng.random(n) < cfg.reward_advice)
            if graded.any():
                expert = self.expert_tactic.assign(ally_pos_m, ok, tracks)
                grade = np.where(graded, np.where(rows == expert, 1.0, -1.0), 0.0)
        sampled = rows
        if k and self.console:
            orders = self.stack.supervisor.orders
            rows, ordered = self._ordered(orders, ok, rows, tracks)
            advised = advised | ordered
            sampled = np.where(orders.motion_on[:n], -1, rows)
        self._close(feats, done=False)
        self.pending = (feats, sampled.copy(), advised)
        self.reward_h = np.zeros(n)
        if grade is not None:
            self.advise_reward(grade)
        self.decisions += 1
        self.advised_decisions += bool(advised.any())
        return rows

    def _advice(self, ok: np.ndarray, greedy: np.ndarray, ally_pos_m, tr) -> tuple[np.ndarray, np.ndarray]:
        if self.operator is None:
            rows = self.expert_tactic.assign(ally_pos_m, ok, tr)
            return rows, ok & (rows >= 0)
        return self._ordered(self.shadow.orders, ok, greedy, tr)

    def advise_reward(self, signs: np.ndarray) -> None:
        """Reward advice on the pending decision: r_H = ``r_h_scale`` x ``signs[i]`` (+1, -1, 0) on
        drone i's sample (the operator's ``reward D +1|-1``, or the pseudo-human's grade)."""
        if self.pending is None:
            return
        signs = np.asarray(signs, dtype=float)[: self.reward_h.shape[0]]
        self.reward_h[: signs.shape[0]] += self.learner.cfg.r_h_scale * signs
        self.rewarded += int(np.count_nonzero(signs))

    @staticmethod
    def _ordered(orders, ok: np.ndarray, own: np.ndarray, tr) -> tuple[np.ndarray, np.ndarray]:
        """The rows of the tracks ``orders`` name (``own`` for the other drones) and which drones they name."""
        ordered = orders.target_id[: ok.shape[0]]
        at = tr.index_of(ordered)
        take = ok & (ordered != NO_TARGET) & (at >= 0)
        return np.where(take, at, own), take

    def _close(self, feats2: np.ndarray | None, *, done: bool) -> None:
        """The samples of the pending decision, now that the next one (``feats2``) is known."""
        if self.pending is None:  # the ticks before the first decision: no sample to credit
            self.reward, self.steps = 0.0, 0
            return
        feats, rows, advised = self.pending
        for i in np.flatnonzero(rows >= 0).tolist():
            nxt = feats2[i] if feats2 is not None and i < feats2.shape[0] else np.zeros((0, N_FEATURES), np.float32)
            buf = self.learner.b_h if advised[i] else self.learner.b_a
            buf.add(feats[i], int(rows[i]), self.reward + self.reward_h[i], nxt, done, max(self.steps, 1))
        self.pending, self.reward, self.steps = None, 0.0, 0
        for _ in range(self.learner.cfg.updates_per_decision):
            info = self.learner.update()
            if info is not None:
                self.info = info

    def after_step(self, tick) -> None:
        cfg = self.learner.cfg
        self.ticks += 1
        gained = int(tick.status.neutralized) - self.neutralized
        self.neutralized = int(tick.status.neutralized)
        r = cfg.kill_reward * gained - cfg.tick_cost
        if tick.status.done:
            r += cfg.success_reward if tick.status.outcome == "success" else 0.0
            r += cfg.defeat_reward if tick.status.outcome == "defeat" else 0.0
        self.reward += r * (cfg.gamma ** (self.steps / cfg.decide_every))
        self.steps += 1
        self.last = tick

    def end(self, tick) -> None:
        self._close(None, done=bool(tick.status.done))


def _read_resume(out: Path) -> dict:
    last = out / "last.pt"
    if not last.exists():
        raise UserError(f"--resume {out}: no checkpoint (last.pt) in that directory")
    ck = checkpoint.read(last)
    if ck.get("layer") != "tactics":
        raise UserError(f"--resume {out}: last.pt is not a tactics-layer training checkpoint")
    return ck


class TacticsRun:
    """A tactics-layer training in ``out`` (new, or resumed from its ``last.pt`` with its saved
    config): the learner, the ``LearnedTactic`` it flies (the scorer being trained), the episode
    hooks of steps 1-3 and the per-trial outputs. ``train_tactics`` feeds it from a headless loop,
    the ground station (``gcs.app.learning.LiveTactics``) from its own, with ``console=True``.
    ``station``: the keys the station decides on a resumed run (its scenario, its drone layer);
    ``scenario``: the station's (default: ``cfg.scenario``'s)."""

    def __init__(
        self,
        cfg: TacticsConfig | None,
        out: str | Path | None,
        *,
        resume: bool = False,
        console: bool = False,
        station: dict[str, Any] | None = None,
        scenario: Scenario | None = None,
    ) -> None:
        self.out = Path(out) if out is not None else None
        ck = None
        if resume:
            assert self.out is not None
            ck = _read_resume(self.out)
            cfg = tactics_config({**ck["config"], **(station or {})}, f"{self.out}/last.pt config")
        assert cfg is not None
        self.cfg = cfg
        self.scenario = scenario if scenario is not None else load_scenario(cfg.scenario)
        if console and cfg.mix:
            raise UserError("mix: a station flies the swarm's scenario only")
        self.scenarios = [self.scenario, *(load_scenario(name) for name in cfg.mix)]
        if self.out is not None and not resume:
            if self.out.exists() and any(self.out.iterdir()):
                raise UserError(f"--out {self.out}: exists and is not empty (use --resume {self.out} to continue it)")
            (self.out / "checkpoints").mkdir(parents=True, exist_ok=True)
            # deferred: yaml only when a run directory is written
            import yaml

            (self.out / "config.yaml").write_text(yaml.safe_dump(to_mapping(cfg), sort_keys=False))
        torch.set_num_threads(cfg.threads)
        torch.manual_seed(cfg.seed)  # the scorer's initial weights (a resumed run loads its own)
        self.learner = TacticsLearner(cfg, None if ck is None else ck["learner"])
        self.trials_done = 0 if ck is None else int(ck["trials_done"])
        self.history: list[bool] = [] if ck is None else list(ck["history"])
        if ck is not None:
            torch.set_rng_state(ck["torch_rng"])
            _truncate(self.out / "metrics.jsonl", self.trials_done)
        if ck is None and self.out is not None:  # trial 0: the untrained scorer, to compare a trained one with
            save_tactics(
                self.out / "checkpoints" / "trial_000000.pt",
                self.learner.scorer,
                {"config": to_mapping(cfg), "trials": 0},
            )
        # per scenario: a tactic (the one scorer, the scenario's area and speeds) and its hooks
        self.tactics = [
            LearnedTactic(self.learner.scorer, sc.params, decide_every=cfg.decide_every) for sc in self.scenarios
        ]
        self.all_hooks = [_TacticsTraining(self.learner, t, t_sc.params, console=console)
                          for t, t_sc in zip(self.tactics, self.scenarios, strict=True)]  # fmt: skip
        self.tactic, self.hooks = self.tactics[0], self.all_hooks[0]
        self.t0 = time.perf_counter()

    def flies(self) -> int:
        """The index in ``scenarios`` of trial ``trials_done + 1``'s scenario."""
        return self.trials_done % len(self.scenarios)

    def begin_trial(self, stack: DecisionStack) -> None:
        """Before trial ``trials_done + 1``, flown by ``stack`` (with ``tactics[flies()]``): its epsilon."""
        self.hooks = self.all_hooks[self.flies()]
        self.hooks.stack = stack
        self.hooks.eps = self.cfg.epsilon(self.trials_done)

    def trial_done(self, res, seed: int | None) -> dict[str, Any]:
        """The trial's metrics row (``res``: how trial ``seed`` ended); ``last.pt``, and the checkpoints when due (with a run directory)."""
        h, learner = self.hooks, self.learner
        scenario = self.scenarios[self.flies()].name
        self.history.append(res.outcome == "success")
        self.trials_done += 1
        row = {
            "trial": self.trials_done,
            "scenario": scenario,
            "seed": seed,
            "outcome": res.outcome,
            "ticks": res.ticks,
            "neutralized": res.neutralized,
            "epsilon": round(h.eps, 4),
            "decisions": h.decisions,
            "advised_decisions": h.advised_decisions,
            "rewarded": h.rewarded,
            "b_h": len(learner.b_h),
            "b_a": len(learner.b_a),
            "updates": learner.updates,
            **{key: round(v, 5) for key, v in h.info.items()},
            "success_rate_20": self.success_rate_20,
            "wall_s": round(time.perf_counter() - self.t0, 2),
        }
        if self.out is not None:
            _save_trial(self.out, self.cfg, learner, self.trials_done, self.history, row)
        return row

    def save_scorer(self) -> None:
        """``tactics.pt`` now (a live training has no last trial: it is written when the station stops)."""
        if self.out is not None and self.trials_done:
            save_tactics(
                self.out / "tactics.pt",
                self.learner.scorer,
                {"config": to_mapping(self.cfg), "trials": self.trials_done},
            )

    @property
    def success_rate_20(self) -> float:
        last = self.history[-20:]
        return round(sum(last) / len(last), 3) if last else 0.0


def train_tactics(
    cfg: TacticsConfig | None,
    out: str | Path | None,
    *,
    resume: bool = False,
    progress: bool = False,
    make_link: LinkFactory = inproc_link,
) -> dict[str, Any]:
    """Run (or resume, from ``out/last.pt`` with its saved config) a tactics-layer training."""
    run = TacticsRun(cfg, out, resume=resume)
    cfg = run.cfg
    names = [cfg.scenario, *cfg.mix]
    start = run.trials_done
    links, flights = [], []  # per scenario: (link, observer, stack)
    bar = _Progress(cfg.trials, start, progress)
    try:
        for name, sc, tactic in zip(names, run.scenarios, run.tactics, strict=True):
            ai, obs_velocity = load_drone_policy(cfg.drone_policy, sc)
            links.append(make_link(cfg.link, name if cfg.link == "mavlink" else sc))
            stack = DecisionStack(sc.params, ai, tactic=tactic, obs_velocity=obs_velocity, require_link_up=False)
            flights.append((links[-1], Observer(cfg.observation, links[-1], sc), stack))
        for k in range(start, cfg.trials):
            link, observer, stack = flights[run.flies()]
            run.begin_trial(stack)
            seed = trial_seed(cfg.seed, k)
            run.trial_done(run_episode(link, stack, observer, seed, hooks=run.hooks), seed)
            bar.update(run.success_rate_20, run.hooks.eps)
    finally:
        bar.close()
        for link in links:
            link.close()
    return {
        "trials": cfg.trials,
        "trials_session": cfg.trials - start,
        "updates": run.learner.updates,
        "success_rate_last_20": run.success_rate_20,
        "scorer": run.learner.scorer,
    }


def _truncate(path: Path, n: int) -> None:
    if path.exists():
        lines = path.read_text().splitlines(keepends=True)
        path.write_text("".join(lines[:n]))


def _save_trial(out: Path, cfg: TacticsConfig, learner: TacticsLearner, done: int, history, row: dict) -> None:
    """The trial's metrics row, then ``last.pt`` (atomically), the numbered checkpoint and ``tactics.pt`` when due.
    A kill between the two leaves a row past ``last.pt``'s trials: resume cuts it."""
    with (out / "metrics.jsonl").open("a") as fh:
        fh.write(json.dumps(row) + "\n")
    meta = {"config": to_mapping(cfg), "trials": done}
    checkpoint.write(
        out / "last.pt",
        {
            "layer": "tactics",
            "config": to_mapping(cfg),
            "learner": learner.state(),
            "trials_done": done,
            "history": history,
            "torch_rng": torch.get_rng_state(),
        },
    )
    if done % cfg.checkpoint_every == 0 or done == cfg.trials:
        save_tactics(out / "checkpoints" / f"trial_{done:06d}.pt", learner.scorer, meta)
    if done == cfg.trials:
        save_tactics(out / "tactics.pt", learner.scorer, meta)


__all__ = ["TacticsConfig", "TacticsLearner", "TacticsRun", "tactics_loss", "train_tactics"]
