"""The HITL learner of the paper (Section III, steps 1-3) for the drone layer, top to bottom.

Read it like a CleanRL script: ``TrainConfig`` holds every knob (it is also the ``cuas train``
flags and the YAML), ``Learner`` holds the networks and the update (step 3), and ``train`` is the
loop: trials over a ``Link``, each tick link -> tracker -> ``DecisionStack`` -> commands, the
per-drone samples routed to B_H or B_A by their source tag (step 2), epsilon-greedy with expert
advice (step 1), a gradient update every ``train_every`` ticks, metrics and checkpoints.

Names follow the paper: ``epsilon_k`` (exploration probability, diminishing per trial), ``phi_h``
(probability that the expert acts during exploration), ``B_H``/``B_A`` (human and AI buffers),
``advice`` (probability that a batch row is drawn from B_H), ``r_h`` (the expert's reward
advice), ``lambda_q`` (critic regularisation), ``beta`` (self learning vs imitation),
``lambda_g`` (actor regularisation).

Step 3, as implemented (the stabilisers beyond the paper are marked +):

    y    = r + r_H + gamma (1 - done) min_{q=1,2} Q'_q(x', g'(x'))        + twin critics, target nets
    L_Q  = sum_q mean (Q_q(x, u) - y)^2 + lambda_q mean Q_q(x, u)^2
    L_g  = beta * mean(-Q_1(x, g(x))) / mean|Q_1|                          + Q scale normalisation
         + (1 - beta) * mean_{human rows [, Q-filter]} ||g(x) - u||^2
         + lambda_g * mean ||z(x)||^2                                     (z: actor pre-activation)

with the actor and the target networks updated every ``policy_delay`` critic updates (+, TD3)
and Polyak averaging ``tau`` (+). The Q-filter (+, Nair et al. 2018) keeps a human row in the
imitation term only where Q_1(x, u_H) > Q_1(x, g(x)), so bad advice cannot drag the actor down.
The reward the learner optimises is documented in ``docs/learning.md``. On a CPU the update is
one compiled pass over these formulas (``policies.update_kernel``, gradients by hand); torch's
autograd and Adam (``Learner._torch_update``) are its reference and the GPU path.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
import torch.nn.functional as F
from torch.optim.adam import adam as adam_step
from torch.optim.optimizer import _get_scalar_dtype

from policies import checkpoint, update_kernel
from policies.buffers import Buffer, route, sample_batch
from policies.drone import ACT_DIM, Actor, Critic, flatten, layer_sizes, obs_dim
from policies.experts import ActorPolicy, load_expert
from policies.rollout import EpisodeHooks, LinkFactory, Observer, inproc_link, run_episode
from policies.samples import transitions
from policies.stack import DecisionStack
from sim_vehicles.config import from_mapping, to_mapping
from sim_vehicles.errors import ConfigError, UserError
from sim_vehicles.scenario import load_scenario
from policies.demonstrations import load_demonstrations

PROB = {"range": (0.0, 1.0)}
POS = {"range": (0.0, None)}


@dataclass(frozen=True, kw_only=True)
class TrainConfig:
    """Every knob of ``cuas train`` (flag ``--name-with-dashes``, YAML key ``name``)."""

    # -- the run ---------------------------------------------------------------------------
    scenario: str = "default"
    """Scenario name or YAML path."""
    trials: int = field(default=300, metadata={"range": (1, 10_000_000)})
    """Number of training trials (episodes)."""
    seed: int = field(default=0, metadata={"range": (0, 2**31 - 1)})
    """Seeds the learner (torch, numpy) and the trials' world seeds."""
    link: Literal["mavlink", "inproc"] = "mavlink"
    """Which link drives the world: lockstep MAVLink/UDP or in-process calls."""
    observation: Literal["tracks", "truth"] = "tracks"
    """Where the drone layer's relative positions come from (truth: in-process ablation only)."""
    tactic: Literal["closest", "threat"] = "threat"
    """Tactics layer used while training."""
    expert: str = "heuristic"
    """The pseudo-human: heuristic, away (deliberately bad), pretrained, or a checkpoint path."""
    device: str = "cpu"
    """torch device for the updates (cpu, cuda, cuda:1, ...)."""
    threads: int = field(default=1, metadata={"range": (1, 256)})
    """torch CPU threads (networks this small are fastest on one)."""
    checkpoint_every: int = field(default=10, metadata={"range": (1, None)})
    """Save a resumable checkpoint every this many trials."""
    log_updates: int = field(default=100, metadata={"range": (0, None)})
    """Write the losses of the first this many updates to updates.jsonl (determinism checks)."""

    # -- step 1: data generation -----------------------------------------------------------
    advice: float = field(default=0.2, metadata=PROB)
    """Advice probability: share of every batch drawn from B_H; also the default phi_h and reward advice."""
    phi_h: float | None = field(default=None, metadata=PROB)
    """phi_H: probability that the expert acts when a drone explores (default: advice)."""
    reward_advice: float | None = field(default=None, metadata=PROB)
    """Probability that the expert grades a sample with r_H (default: advice)."""
    eps_start: float = field(default=1.0, metadata=PROB)
    """epsilon_0: exploration probability of the first trial."""
    eps_end: float = field(default=0.05, metadata=PROB)
    """Floor of epsilon_k."""
    eps_decay_trials: int = field(default=100, metadata={"range": (1, None)})
    """epsilon_k decreases linearly from eps_start to eps_end over this many trials."""
    noise_speed: float = field(default=0.2, metadata=POS)
    """w^en on the speed ratio (Gaussian std)."""
    noise_angle_rad: float = field(default=0.6, metadata=POS)
    """w^en on the moving angle (Gaussian std, rad)."""

    # -- reward ----------------------------------------------------------------------------
    reward: Literal["shaped", "paper"] = "shaped"
    """shaped: progress toward the target + kill bonus (docs/learning.md); paper: the world's r^i."""
    kill_bonus: float = field(default=2.0, metadata=POS)
    """Shaped reward for neutralizing the assigned target."""
    r_h_scale: float = field(default=0.25, metadata=POS)
    """r_H = -r_h_scale * ||u - u_H||^2 on the samples the expert grades."""

    # -- step 2 and 3: learning --------------------------------------------------------------
    gamma: float = field(default=0.95, metadata=PROB)
    """Discount factor gamma."""
    beta: float = field(default=0.5, metadata=PROB)
    """beta: 1 = pure self learning (-Q), 0 = pure imitation (BC on B_H rows)."""
    lambda_q: float = field(default=1e-4, metadata=POS)
    """lambda_Q: L2 regularisation of the critic's output."""
    lambda_g: float = field(default=1e-3, metadata=POS)
    """lambda_g: L2 regularisation of the actor's (pre-activation) output."""
    q_filter: bool = False
    """Imitate a human row only where the critic rates the advice above the actor's action."""
    lr_actor: float = field(default=1e-3, metadata={"range": (1e-8, 1.0)})
    """alpha_g: Adam step size of the actor."""
    lr_critic: float = field(default=1e-3, metadata={"range": (1e-8, 1.0)})
    """alpha_Q: Adam step size of the critics."""
    batch_size: int = field(default=128, metadata={"range": (1, 1_000_000)})
    """n_B: rows per batch."""
    buffer_size: int = field(default=200_000, metadata={"range": (1, 100_000_000)})
    """Capacity of each of B_H and B_A (samples)."""
    learning_starts: int = field(default=1000, metadata={"range": (0, None)})
    """Samples collected before the first update."""
    train_every: int = field(default=4, metadata={"range": (1, None)})
    """Ticks between updates."""
    policy_delay: int = field(default=2, metadata={"range": (1, None)})
    """Critic updates per actor and target update."""
    tau: float = field(default=0.01, metadata=PROB)
    """Polyak coefficient of the target networks."""
    grad_clip: float = field(default=10.0, metadata=POS)
    """Gradient-norm clipping of every update (0: off)."""
    compiled_update: bool = update_kernel.compiled_by_default()
    """Step 3 as one compiled pass (policies.update_kernel) on a CPU; false or on a GPU: torch's autograd and Adam."""
    hidden: tuple[int, ...] = (64, 64)
    """Hidden layer widths of the actor and the critics."""
    obs_velocity: bool = False
    """Add the target track's velocity to the observation."""

    # -- offline pre-training from demonstrations --------------------------------------------
    demonstrations: str = ""
    """A demonstrations .npz (``cuas trials export``): loaded into B_H before training."""
    pretrain_updates: int = field(default=0, metadata={"range": (0, None)})
    """Updates on the demonstrations alone (all rows from B_H) before the first trial."""

    def validate(self, where: str = "") -> None:
        if not self.hidden or any(h < 1 for h in self.hidden):
            raise ConfigError(f"{where + '.' if where else ''}hidden: positive layer widths expected")
        if self.pretrain_updates and not self.demonstrations:
            raise ConfigError("pretrain_updates: needs demonstrations")

    @property
    def phi(self) -> float:
        return self.advice if self.phi_h is None else self.phi_h

    @property
    def grade(self) -> float:
        return self.advice if self.reward_advice is None else self.reward_advice


def epsilon(cfg: TrainConfig, k: int) -> float:
    """epsilon_k for trial k (0-based): linear decay to eps_end."""
    frac = min(1.0, k / cfg.eps_decay_trials)
    return cfg.eps_start + (cfg.eps_end - cfg.eps_start) * frac


def trial_seed(seed: int, k: int) -> int:
    """World seed of training trial k: disjoint from the evaluation seeds (0 .. 2^31)."""
    return 2**31 + seed * 1_000_003 + k


class Learner:
    """Actor g, twin critics Q_1, Q_2, their target networks, and step 3's update."""

    def __init__(self, cfg: TrainConfig, device: torch.device) -> None:
        self.cfg = cfg
        self.device = device
        n_obs = obs_dim(cfg.obs_velocity)
        self.actor = Actor(n_obs, cfg.hidden).to(device)
        self.q1, self.q2 = Critic(n_obs, cfg.hidden).to(device), Critic(n_obs, cfg.hidden).to(device)
        self.actor_t = Actor(n_obs, cfg.hidden).to(device)
        self.q1_t, self.q2_t = Critic(n_obs, cfg.hidden).to(device), Critic(n_obs, cfg.hidden).to(device)
        for src, dst in ((self.actor, self.actor_t), (self.q1, self.q1_t), (self.q2, self.q2_t)):
            dst.load_state_dict(src.state_dict())
        # every parameter is a view of one flat tensor (the online networks' in ``_online``, the
        # targets' in ``_target``), so that Adam and the Polyak averaging are a few operations on
        # one tensor each instead of the same operations once per parameter (``_Flat``); the same
        # element-wise arithmetic, the same numbers
        self._actor_params = list(self.actor.parameters())
        self._critic_params = [*self.q1.parameters(), *self.q2.parameters()]
        self._online = _Flat(self._actor_params + self._critic_params)
        self._target = _Flat([*self.actor_t.parameters(), *self.q1_t.parameters(), *self.q2_t.parameters()])
        n_actor = sum(p.numel() for p in self._actor_params)
        self._actor_vec, self._critic_vec = self._online.flat[:n_actor], self._online.flat[n_actor:]
        self.opt_actor = torch.optim.Adam([self._actor_vec], lr=cfg.lr_actor, foreach=True)
        self.opt_critic = torch.optim.Adam([self._critic_vec], lr=cfg.lr_critic, foreach=True)
        self.updates = 0
        self.last: dict[str, float] = {}
        self.compiled = cfg.compiled_update and device.type == "cpu"
        self._views: dict[int, tuple] = {}  # _adam_views
        if self.compiled:  # the kernel's views of the flat tensors, its gradients and the layer widths
            self._np_online = self._online.flat.detach().numpy()
            self._np_target = self._target.flat.detach().numpy()
            self._grad_actor = np.zeros(self._actor_vec.numel(), dtype=np.float32)
            self._grad_critic = np.zeros(self._critic_vec.numel(), dtype=np.float32)
            self._sizes = (layer_sizes(self.actor.net), layer_sizes(self.q1.net))

    def update(self, batch: dict[str, np.ndarray], human: np.ndarray) -> dict[str, float]:
        """One step-3 update on a batch; ``human`` marks the rows drawn from B_H."""
        out = self._compiled_update(batch, human) if self.compiled else self._torch_update(batch, human)
        self.last = out
        return out

    def _adam_views(self, opt: torch.optim.Adam, vec: torch.Tensor) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Numpy views of ``opt``'s state of ``vec`` (``_adam_state``): the step (0-d), exp_avg and
        exp_avg_sq; kept while the state holds the same tensors (a loaded state has new ones)."""
        st = _adam_state(opt, vec)
        key = (st["step"], st["exp_avg"], st["exp_avg_sq"])
        hit = self._views.get(id(opt))
        if hit is None or any(a is not b for a, b in zip(hit[0], key)):
            hit = self._views[id(opt)] = (key, tuple(t.numpy() for t in key))
        return hit[1]

    def _compiled_update(self, batch: dict[str, np.ndarray], human: np.ndarray) -> dict[str, float]:
        """``_torch_update``'s arithmetic in one compiled pass (``policies.update_kernel``) on the
        same parameters and Adam state, to float32 rounding."""
        cfg = self.cfg
        rows = len(human)
        if any(len(v) != rows for v in batch.values()):  # the pass reads every array by the batch's rows
            raise ValueError(f"update: batch arrays of {sorted({len(v) for v in batch.values()})} rows for {rows} flags")
        self.updates += 1
        do_actor = self.updates % cfg.policy_delay == 0
        f32 = np.float32
        step_c, m_c, v_c = self._adam_views(self.opt_critic, self._critic_vec)
        step_c += 1  # torch's step tensor, through its numpy view (a torch op costs ~10 us of dispatch)
        if do_actor:  # the actor's Adam state, created at its first step as torch's Adam creates it
            step_a, m_a, v_a = self._adam_views(self.opt_actor, self._actor_vec)
            step_a += 1
        else:  # the pass does not touch the actor's state then
            m_a = v_a = np.zeros(0, dtype=f32)
            step_a = np.zeros((), dtype=f32)
        (g_c,), (g_a,) = self.opt_critic.param_groups, self.opt_actor.param_groups
        res = np.zeros(5)
        update_kernel.update(
            np.ascontiguousarray(batch["obs"], dtype=f32), np.ascontiguousarray(batch["act"], dtype=f32),
            np.ascontiguousarray(batch["next_obs"], dtype=f32), np.ascontiguousarray(batch["rew"], dtype=f32),
            np.ascontiguousarray(batch["rew_h"], dtype=f32), np.ascontiguousarray(batch["done"], dtype=f32),
            np.asarray(human, dtype=f32), self._np_online, self._np_target, self._grad_critic, self._grad_actor,
            m_c, v_c, m_a, v_a, float(step_c), float(step_a), *self._sizes, float(cfg.gamma), float(cfg.lambda_q),
            float(cfg.beta), float(cfg.lambda_g), bool(cfg.q_filter), do_actor, float(cfg.grad_clip),
            float(g_c["lr"]), float(g_a["lr"]), *map(float, g_c["betas"]), float(g_c["eps"]), float(cfg.tau), res)
        out = {"update": self.updates, "critic_loss": float(f32(res[0])), "q": float(f32(res[1]))}
        if do_actor:
            n_h = float(np.count_nonzero(human))
            out.update(actor_loss=float(f32(res[2])), bc_loss=float(f32(res[3])),
                       q_filter_pass=float(res[4]) / n_h if n_h > 0 else float("nan"))
        return out

    def _torch_update(self, batch: dict[str, np.ndarray], human: np.ndarray) -> dict[str, float]:
        """Step 3 by torch's autograd and Adam (the reference of the compiled pass; on a GPU)."""
        cfg, dev = self.cfg, self.device
        t = {k: torch.as_tensor(v, device=dev) for k, v in batch.items()}
        h = torch.as_tensor(human, device=dev, dtype=torch.float32)
        x, u, x2 = t["obs"], t["act"], t["next_obs"]
        with torch.no_grad():
            u2 = self.actor_t(x2)
            q_next = torch.minimum(self.q1_t(x2, u2), self.q2_t(x2, u2))
            y = t["rew"] + t["rew_h"] + cfg.gamma * (1.0 - t["done"]) * q_next
        q1, q2 = self.q1(x, u), self.q2(x, u)
        critic_loss = F.mse_loss(q1, y) + F.mse_loss(q2, y) + cfg.lambda_q * ((q1 * q1).mean() + (q2 * q2).mean())
        for p in self._critic_params:
            p.grad = None
        critic_loss.backward()
        _step(self.opt_critic, self._critic_vec, self._critic_params, cfg.grad_clip)
        self.updates += 1
        out = {"update": self.updates, "critic_loss": critic_loss.item(), "q": q1.detach().mean().item()}

        if self.updates % cfg.policy_delay == 0:
            g, z = self.actor.forward_raw(x)
            q_g = self.q1(x, g)
            self_term = -q_g.mean() / (q_g.abs().mean().detach() + 1e-6)
            keep = h
            if cfg.q_filter:
                with torch.no_grad():
                    keep = h * (self.q1(x, u) > q_g).float()
            n_keep = keep.sum()
            bc = (keep * ((g - u) ** 2).sum(dim=1)).sum() / torch.clamp(n_keep, min=1.0)
            actor_loss = cfg.beta * self_term + (1.0 - cfg.beta) * bc + cfg.lambda_g * (z * z).sum(dim=1).mean()
            for p in self._actor_params:
                p.grad = None
            actor_loss.backward()
            _step(self.opt_actor, self._actor_vec, self._actor_params, cfg.grad_clip)
            _polyak(self._target, self._online, cfg.tau)
            n_h = float(h.sum())
            out.update(actor_loss=actor_loss.item(), bc_loss=bc.item(),
                       q_filter_pass=float(n_keep) / n_h if n_h > 0 else float("nan"))
        return out

    def state(self) -> dict[str, Any]:
        """The networks' and the optimizers' state dicts, in the per-parameter form of a
        ``torch.optim.Adam`` over each network's parameters (the checkpoints' format), copied out
        of the flat tensors."""
        st = {name: self.network_state(name) for name in ("actor", "q1", "q2", "actor_t", "q1_t", "q2_t")}
        st["opt_actor"] = _per_parameter(self.opt_actor.state_dict(), self._actor_params)
        st["opt_critic"] = _per_parameter(self.opt_critic.state_dict(), self._critic_params)
        return st

    def network_state(self, name: str = "actor") -> dict[str, torch.Tensor]:
        """A network's state dict with tensors of its own (not views of the flat tensors, which
        ``torch.save`` would write whole)."""
        return {k: v.clone() for k, v in getattr(self, name).state_dict().items()}

    def load(self, st: dict[str, Any]) -> None:
        for name in ("actor", "q1", "q2", "actor_t", "q1_t", "q2_t"):
            getattr(self, name).load_state_dict(st[name])  # copied into the flat tensors' views
        self.opt_actor.load_state_dict(_flattened(st["opt_actor"], self._actor_params))
        self.opt_critic.load_state_dict(_flattened(st["opt_critic"], self._critic_params))
        for opt in (self.opt_actor, self.opt_critic):  # a checkpoint from before foreach: same numbers, faster
            for group in opt.param_groups:
                group["foreach"] = True


class _Flat:
    """Parameters made views of one contiguous tensor ``flat`` (in their order), values kept."""

    def __init__(self, params: list[torch.nn.Parameter]) -> None:
        self.params = params
        self.flat = flatten(params)


def _step(opt: torch.optim.Adam, vec: torch.Tensor, params: list[torch.nn.Parameter], clip: float) -> None:
    """Adam on the flat ``vec`` with the gradients of its ``params``, clipped as
    ``clip_grad_norm_(params, clip, foreach=True)`` clips them: the total norm is the norm of the
    per-parameter norms, and every gradient is scaled by the same clamped factor. Every parameter
    has a gradient here (each network is in its whole loss); one without would step as a zero
    gradient, where a per-parameter Adam would skip it."""
    grads = [p.grad if p.grad is not None else torch.zeros_like(p) for p in params]
    vec.grad = torch.cat([g.reshape(-1) for g in grads])
    if clip > 0:
        total = torch.linalg.vector_norm(torch.stack(torch._foreach_norm(grads, 2.0)), 2.0)
        vec.grad.mul_(torch.clamp(clip / (total + 1e-6), max=1.0))
    state = opt.state.get(vec)
    if not state:  # the first step initialises the optimizer's state
        opt.step()
    else:  # the rest call the function ``Adam.step`` calls, without its per-step bookkeeping
        (group,) = opt.param_groups
        beta1, beta2 = group["betas"]
        adam_step(
            [vec], [vec.grad], [state["exp_avg"]], [state["exp_avg_sq"]], [], [state["step"]],
            foreach=group["foreach"], capturable=group["capturable"], differentiable=group["differentiable"],
            fused=group["fused"], decoupled_weight_decay=group["decoupled_weight_decay"],
            amsgrad=group["amsgrad"], beta1=beta1, beta2=beta2, lr=group["lr"],
            weight_decay=group["weight_decay"], eps=group["eps"], maximize=group["maximize"])
    vec.grad = None


def _adam_state(opt: torch.optim.Adam, vec: torch.Tensor) -> dict[str, torch.Tensor]:
    """``opt``'s state of ``vec``, created as ``Adam.step`` creates it when it has none yet."""
    state = opt.state[vec]
    if not state:
        state["step"] = torch.tensor(0.0, dtype=_get_scalar_dtype())
        state["exp_avg"] = torch.zeros_like(vec, memory_format=torch.preserve_format)
        state["exp_avg_sq"] = torch.zeros_like(vec, memory_format=torch.preserve_format)
    return state


def _polyak(target: _Flat, online: _Flat, tau: float) -> None:
    """Polyak averaging of the target networks, on their flat tensors."""
    with torch.no_grad():
        target.flat.mul_(1.0 - tau)
        target.flat.add_(online.flat, alpha=tau)


def _per_parameter(sd: dict[str, Any], params: list[torch.nn.Parameter]) -> dict[str, Any]:
    """An Adam state dict over one flat tensor -> the same over ``params`` (views split and copied)."""
    (group,) = sd["param_groups"]
    state = {}
    flat = sd["state"].get(0)
    if flat is not None:
        at = 0
        for i, p in enumerate(params):
            n = p.numel()
            state[i] = {k: (v[at : at + n].view_as(p).clone() if k != "step" else v.clone()) for k, v in flat.items()}
            at += n
    return {"state": state, "param_groups": [{**group, "params": list(range(len(params)))}]}


def _flattened(sd: dict[str, Any], params: list[torch.nn.Parameter]) -> dict[str, Any]:
    """An Adam state dict over ``params`` (a checkpoint's) -> the same over their flat tensor."""
    (group,) = sd["param_groups"]
    state = {}
    if sd["state"]:
        per = [sd["state"][i] for i in range(len(params))]
        state[0] = {k: (torch.cat([s[k].reshape(-1) for s in per]) if k != "step" else per[0][k].clone()) for k in per[0]}
    return {"state": state, "param_groups": [{**group, "params": [0]}]}


_NO_COMMANDS = np.zeros((0, 2))


# -- the run directory -------------------------------------------------------------------------

METRICS = ("trial", "seed", "outcome", "ticks", "team_return", "neutralized", "allies_lost", "epsilon",
           "b_h", "b_a", "updates", "critic_loss", "actor_loss", "bc_loss", "q_filter_pass",
           "success_rate_20", "ticks_total", "wall_s")


def config_from(data: dict[str, Any], where: str = "config") -> TrainConfig:
    return from_mapping(TrainConfig, data, where)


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
            raise UserError(f"{cfg.demonstrations}: observations of size {demos.obs.shape[1]}, this drone layer uses {obs_dim(cfg.obs_velocity)}")
        if len(demos) and demos.action.shape[1] != ACT_DIM:
            raise UserError(f"{cfg.demonstrations}: actions of size {demos.action.shape[1]}, this drone layer uses {ACT_DIM}")
    return scenario, device, expert, demos


def _read_checkpoint_for_resume(out: Path) -> dict[str, Any]:
    last = out / "last.pt"
    if not last.exists():
        raise UserError(f"--resume {out}: no checkpoint (last.pt) in that directory")
    return checkpoint.read(last)


def _truncate_metrics(out: Path, n_trials: int) -> None:
    """Keep the first ``n_trials`` rows of the metrics files (the trials the checkpoint contains)."""
    csv_path, jl_path = out / "metrics.csv", out / "metrics.jsonl"
    if csv_path.exists():
        lines = csv_path.read_text().splitlines(keepends=True)
        csv_path.write_text("".join(lines[: 1 + n_trials]))
    if jl_path.exists():
        lines = jl_path.read_text().splitlines(keepends=True)
        jl_path.write_text("".join(lines[:n_trials]))


class _Progress:
    """A tqdm bar on stderr with the running success rate (silent when disabled)."""

    def __init__(self, total: int, initial: int, enabled: bool) -> None:
        self.bar = None
        if enabled:
            from tqdm import tqdm

            self.bar = tqdm(total=total, initial=initial, unit="trial", file=sys.stderr, dynamic_ncols=True)

    def update(self, success: float, eps: float) -> None:
        if self.bar is not None:
            self.bar.set_postfix_str(f"success {success:.0%} eps {eps:.2f}")
            self.bar.update(1)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


# -- the loop ----------------------------------------------------------------------------------

def train(cfg: TrainConfig, out: str | Path | None, *, resume: bool = False, progress: bool = False,
          link=None, make_link: LinkFactory = inproc_link) -> dict[str, Any]:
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
            raise UserError(f"--resume {out_dir}: last.pt is not a complete training checkpoint ({type(exc).__name__})") from None
        _truncate_metrics(out_dir, start)
    elif demos is not None and len(demos):
        b_h.add(obs=demos.obs, act=demos.action, rew=demos.reward, rew_h=np.zeros(len(demos)),
                next_obs=demos.next_obs, done=demos.done.astype(np.float32))
        for _ in range(cfg.pretrain_updates):  # offline pre-training: every row from B_H
            batch, human = sample_batch(rng, b_h, b_a, cfg.batch_size, 1.0)
            learner.update(batch, human)

    ai = ActorPolicy(learner.actor, cfg.obs_velocity, name="learner")
    stack = DecisionStack(p, ai, tactic=cfg.tactic, expert=expert, obs_velocity=cfg.obs_velocity,
                           require_link_up=False)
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
                "trial": k + 1, "seed": seed, "outcome": last.outcome, "ticks": run.ticks,
                "team_return": round(run.team_return, 4), "neutralized": last.neutralized,
                "allies_lost": last.allies_lost, "epsilon": round(eps, 4), "b_h": len(b_h), "b_a": len(b_a),
                "updates": learner.updates,
                **{kk: (round(float(np.mean(v)), 6) if v else "") for kk, v in losses.items()},
                "success_rate_20": round(float(np.mean(recent)), 4), "ticks_total": ticks_total,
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
        "trials": cfg.trials, "updates": learner.updates, "ticks": ticks_total, "ticks_session": ticks_total - ticks_at_start,
        "wall_s": wall,
        "cpu_s": time.process_time() - c0,
        "success_rate_last_20": float(np.mean(history[-20:])) if history else 0.0,
        "success_rate_all": float(np.mean(history)) if history else 0.0,
        "update_log": update_log, "learner": learner,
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

    def __init__(self, cfg: TrainConfig, rng: np.random.Generator, learner: Learner, b_h: Buffer, b_a: Buffer,
                 stack: DecisionStack, observer: Observer, grader, params, ticks_total: int, update_log: list,
                 upd_file) -> None:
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
        tr = transitions(dec, tick.status.neutralized, nxt, tracks2, killed_ids, obs_velocity=cfg.obs_velocity,
                         reward=cfg.reward, kill_bonus=cfg.kill_bonus, v_step_m=self.v_step)
        if len(tr):
            graded = rng.random(len(tr)) < cfg.grade
            cmd_h = _NO_COMMANDS
            if self.grader is not None and graded.any():  # reward advice r_H: the expert's commands
                cmd_h = np.ascontiguousarray(self.grader.act(tr.rel_m[graded], tr.target_vel_m_s[graded]),
                                             dtype=float).reshape(-1, 2)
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


def _save(out_dir: Path, cfg: TrainConfig, learner: Learner, b_h: Buffer, b_a: Buffer, rng, trials_done: int,
          ticks_total: int, history: list[bool]) -> None:
    """Checkpoint (resumable) plus the small policy file, both atomically."""
    conf = to_mapping(cfg)
    data = {
        "config": conf, "learner": learner.state(), "actor": learner.network_state(),
        "b_h": b_h.state(), "b_a": b_a.state(), "numpy_rng": rng.bit_generator.state,
        "torch_rng": torch.get_rng_state(), "trials_done": trials_done, "ticks_total": ticks_total,
        "history": list(history), "updates": learner.updates,
    }
    ck = out_dir / "checkpoints" / f"trial_{trials_done:06d}.pt"
    checkpoint.write(ck, {"config": conf, "actor": learner.network_state(), "trials_done": trials_done})
    checkpoint.write(out_dir / "last.pt", data)
    checkpoint.write(out_dir / "policy.pt", {"config": conf, "actor": learner.network_state(), "trials_done": trials_done})


def config_fields() -> list[dataclasses.Field]:
    return [f for f in dataclasses.fields(TrainConfig) if f.init]
