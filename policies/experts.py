"""Experts (pseudo-humans) for the drone layer: they act through supervision as Source.EXPERT.

Every expert maps rows of (relative position target - drone, target velocity) to
(speed ratio, moving angle) commands, like the actor, so that any of them can advise the
learner or fly the drones in evaluation (``--policy heuristic``).

- ``Heuristic``: the analytical interceptor: lead pursuit to the intercept point computed from
  the track's velocity and the drone's top speed; in the last step it aims at where the target
  will be after one tick, at the speed that lands it there.
- ``CheckpointExpert``: a trained actor (any checkpoint can advise another run).
- ``Away``: a deliberately bad expert (flies away from the target), to test the Q-filter.
"""

from __future__ import annotations

from pathlib import Path
from typing import Protocol

import numpy as np
import torch

from policies import checkpoint
from policies.drone import actor_command, flatten, layer_sizes, observe
from policies.tactics import intercept_rows
from sim_vehicles.compiled import kernel
from sim_vehicles.errors import UserError


class Expert(Protocol):
    name: str

    def act(self, rel_m: np.ndarray, target_vel_m_s: np.ndarray) -> np.ndarray:
        """(M, 2) relative positions and target velocities -> (M, 2) (speed ratio, angle)."""
        ...


class Heuristic:
    """Lead pursuit to the intercept point at top speed (see the module docstring)."""

    name = "heuristic"

    def __init__(self, v_max_m_s: float = 10.0, dt_s: float = 1.0) -> None:
        self.v_max = v_max_m_s
        self.dt = dt_s

    def act(self, rel_m: np.ndarray, target_vel_m_s: np.ndarray) -> np.ndarray:
        rel = np.ascontiguousarray(rel_m, dtype=float).reshape(-1, 2)
        vel = np.ascontiguousarray(target_vel_m_s, dtype=float).reshape(-1, 2)
        if rel.shape != vel.shape:  # the compiled pass reads them row by row, unchecked
            raise ValueError(f"heuristic: {rel.shape[0]} relative positions and {vel.shape[0]} velocities")
        return lead_command(rel, vel, float(self.v_max), float(self.dt))


@kernel("policies.kernels:lead_command")
def lead_command(rel_m: np.ndarray, vel_m_s: np.ndarray, v_max_m_s: float, dt_s: float) -> np.ndarray:
    """Lead pursuit (M, 2): aim at where the target will be at the intercept time tau
    (``intercept_rows`` at top speed), at least one tick ahead (one tick when there is no
    intercept), at the speed ratio that gets there in one tick, capped at 1:

        aim = rel + v max(tau, dt);   (speed ratio, angle) = (min(|aim| / (v_max dt), 1), atan2(aim))
    """
    tau = intercept_rows(rel_m, vel_m_s, v_max_m_s)
    lead = np.where(np.isfinite(tau), np.maximum(tau, dt_s), dt_s)
    aim = rel_m + vel_m_s * lead[:, None]
    speed = np.clip(np.sqrt(aim[:, 0] * aim[:, 0] + aim[:, 1] * aim[:, 1]) / (v_max_m_s * dt_s), 0.0, 1.0)
    return np.stack((speed, np.arctan2(aim[:, 1], aim[:, 0])), axis=1)


class Away:
    """Bad advice: full speed straight away from the target."""

    name = "away"

    def act(self, rel_m: np.ndarray, target_vel_m_s: np.ndarray) -> np.ndarray:
        rel = np.asarray(rel_m, dtype=float).reshape(-1, 2)
        return np.stack((np.ones(rel.shape[0]), np.arctan2(-rel[:, 1], -rel[:, 0])), axis=1)


class ActorPolicy:
    """A torch actor as a command source (the AI of an evaluation or of training, or an expert).

    It acts with ``drone.actor_command`` (a compiled forward pass) on the actor's current
    parameters, which it reads in place (made views of one flat tensor if they are not already):
    each call sees the latest update, and a torch forward of a few rows, a dozen operations of
    dispatch, is not paid per tick. A CUDA actor's parameters are copied to the CPU per call."""

    def __init__(self, actor: torch.nn.Module, obs_velocity: bool, name: str = "actor") -> None:
        self.actor = actor
        self.obs_velocity = obs_velocity
        self.name = name
        self._flat = flatten(list(actor.parameters()))
        self._cpu = self._flat.numpy() if self._flat.device.type == "cpu" else None
        self._sizes = layer_sizes(actor.net)

    def act(self, rel_m: np.ndarray, target_vel_m_s: np.ndarray) -> np.ndarray:
        return self.act_observed(observe(rel_m, target_vel_m_s if self.obs_velocity else None))

    def act_observed(self, obs: np.ndarray) -> np.ndarray:
        """Commands for observation rows (``drone.observe``'s, with this policy's velocity option)."""
        w = self._cpu if self._cpu is not None else self._flat.detach().cpu().numpy()
        return actor_command(obs, w, self._sizes)


def load_expert(spec: str, v_max_m_s: float = 10.0, dt_s: float = 1.0) -> Expert:
    """``heuristic``, ``away``, ``pretrained`` or a checkpoint path; UserError if it cannot load."""
    if spec == "heuristic":
        return Heuristic(v_max_m_s, dt_s)
    if spec == "away":
        return Away()
    path = checkpoint.pretrained_path() if spec == "pretrained" else Path(spec)
    if spec != "pretrained" and path.suffix != ".pt" and not path.exists():
        raise UserError(f"expert {spec!r}: not heuristic, away, pretrained or a checkpoint file")
    actor, obs_velocity, _ = checkpoint.load_policy(path)
    return ActorPolicy(actor, obs_velocity, name=str(spec))
