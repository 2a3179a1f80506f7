"""Every knob of a HITL training (``TrainConfig``: the ``cuas train`` flags and the YAML), the
exploration schedule ``epsilon_k`` and the training trials' world seeds.

Names follow the paper (Section III): ``epsilon_k`` (exploration probability, diminishing per
trial), ``phi_h`` (probability that the expert acts during exploration), ``B_H``/``B_A`` (human
and AI buffers), ``advice`` (probability that a batch row is drawn from B_H), ``r_h`` (the
expert's reward advice), ``lambda_q`` (critic regularisation), ``beta`` (self learning vs
imitation), ``lambda_g`` (actor regularisation).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Literal

from policies import update_kernel
from policies.tactics_net import TACTIC_CHOICES
from sim_vehicles.config import from_mapping
from sim_vehicles.errors import ConfigError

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
    tactic: str = "threat"
    """Tactics layer used while training: closest, threat, learned (the shipped tactics checkpoint) or learned:PATH."""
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
    reward: Literal["shaped", "potential", "paper"] = "shaped"
    """shaped: progress toward the target + kill bonus; potential: the kill bonus with potential-based shaping at gamma (docs/learning.md); paper: the world's r^i."""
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
        if self.tactic not in TACTIC_CHOICES and not self.tactic.startswith("learned:"):
            raise ConfigError(
                f"{where + '.' if where else ''}tactic {self.tactic!r}: one of {', '.join(TACTIC_CHOICES)} or learned:PATH"
            )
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


def config_from(data: dict[str, Any], where: str = "config") -> TrainConfig:
    return from_mapping(TrainConfig, data, where)


def config_fields() -> list[dataclasses.Field]:
    return [f for f in dataclasses.fields(TrainConfig) if f.init]
