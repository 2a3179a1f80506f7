"""The HITL learner of the paper (Section III, step 3) for the drone layer: ``Learner`` holds
the networks and the update. Its knobs are ``policies.train_config.TrainConfig``; the loop that
feeds it (steps 1 and 2) is ``policies.training``.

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

from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch.optim.adam import adam as adam_step
from torch.optim.optimizer import _get_scalar_dtype

from policies import update_kernel
from policies.drone import Actor, Critic, flatten, layer_sizes, obs_dim
from policies.train_config import TrainConfig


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
            raise ValueError(
                f"update: batch arrays of {sorted({len(v) for v in batch.values()})} rows for {rows} flags"
            )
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
            np.ascontiguousarray(batch["obs"], dtype=f32),
            np.ascontiguousarray(batch["act"], dtype=f32),
            np.ascontiguousarray(batch["next_obs"], dtype=f32),
            np.ascontiguousarray(batch["rew"], dtype=f32),
            np.ascontiguousarray(batch["rew_h"], dtype=f32),
            np.ascontiguousarray(batch["done"], dtype=f32),
            np.asarray(human, dtype=f32),
            self._np_online,
            self._np_target,
            self._grad_critic,
            self._grad_actor,
            m_c,
            v_c,
            m_a,
            v_a,
            float(step_c),
            float(step_a),
            *self._sizes,
            float(cfg.gamma),
            float(cfg.lambda_q),
            float(cfg.beta),
            float(cfg.lambda_g),
            bool(cfg.q_filter),
            do_actor,
            float(cfg.grad_clip),
            float(g_c["lr"]),
            float(g_a["lr"]),
            *map(float, g_c["betas"]),
            float(g_c["eps"]),
            float(cfg.tau),
            res,
        )
        out = {"update": self.updates, "critic_loss": float(f32(res[0])), "q": float(f32(res[1]))}
        if do_actor:
            n_h = float(np.count_nonzero(human))
            out.update(
                actor_loss=float(f32(res[2])),
                bc_loss=float(f32(res[3])),
                q_filter_pass=float(res[4]) / n_h if n_h > 0 else float("nan"),
            )
        return out

    def _torch_update(self, batch: dict[str, np.ndarray], human: np.ndarray) -> dict[str, float]:
        """Step 3 by torch's autograd and Adam (the reference of the compiled pass; on a GPU)."""
        cfg, dev = self.cfg, self.device
        t = {k: torch.as_tensor(v, device=dev) for k, v in batch.items()}
        h = torch.as_tensor(human, device=dev, dtype=torch.float32)
        x, u = t["obs"], t["act"]
        y = self._critic_target(t)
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
            out.update(
                actor_loss=actor_loss.item(),
                bc_loss=bc.item(),
                q_filter_pass=float(n_keep) / n_h if n_h > 0 else float("nan"),
            )
        return out

    def critic_target(self, batch: dict[str, np.ndarray]) -> np.ndarray:
        """The critic target y of every row of ``batch`` (the module's docstring): the world's
        reward, the human's r_H, and the discounted target networks' value of x'."""
        t = {k: torch.as_tensor(v, device=self.device) for k, v in batch.items()}
        return self._critic_target(t).cpu().numpy()

    def _critic_target(self, t: dict[str, torch.Tensor]) -> torch.Tensor:
        with torch.no_grad():
            x2 = t["next_obs"]
            u2 = self.actor_t(x2)
            q_next = torch.minimum(self.q1_t(x2, u2), self.q2_t(x2, u2))
            return t["rew"] + t["rew_h"] + self.cfg.gamma * (1.0 - t["done"]) * q_next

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
            [vec],
            [vec.grad],
            [state["exp_avg"]],
            [state["exp_avg_sq"]],
            [],
            [state["step"]],
            foreach=group["foreach"],
            capturable=group["capturable"],
            differentiable=group["differentiable"],
            fused=group["fused"],
            decoupled_weight_decay=group["decoupled_weight_decay"],
            amsgrad=group["amsgrad"],
            beta1=beta1,
            beta2=beta2,
            lr=group["lr"],
            weight_decay=group["weight_decay"],
            eps=group["eps"],
            maximize=group["maximize"],
        )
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
        state[0] = {
            k: (torch.cat([s[k].reshape(-1) for s in per]) if k != "step" else per[0][k].clone()) for k in per[0]
        }
    return {"state": state, "param_groups": [{**group, "params": [0]}]}
