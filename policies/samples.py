"""Per-drone samples (x, u, r, x', done, source) from two consecutive ticks of the decision stack.

The learner fills its buffers with these, and the live GCS records the same rows in the trial
store (``gcs.store.TrialRecorder.add_samples``), so that demonstrations recorded at the console
have exactly the learner's encoding and reward. A drone contributes a sample for tick t when it
had a target at t and is still functional at t+1; the next observation is relative to the *same*
track at t+1. When that track was destroyed (assessed by the stack, or gone right after this
drone fired while the neutralization count rose) the sample is terminal with the kill bonus; a
track that vanished otherwise gives no sample.

Rewards (see docs/learning.md), with ``Phi = -d / (v_max dt)`` the distance to the target in
ticks at top speed:

- ``shaped`` (the default): progress toward the target, ``Phi(x_{t+1}) - Phi(x_t) = (d_t - d_{t+1})
  / (v_max dt)``, or ``kill_bonus`` on the kill. It is the potential-based shaping below plus a
  cost ``(1 - gamma) d_{t+1} / (v_max dt)`` for the distance left, so it is not policy-invariant:
  it also asks for a quick intercept (measured against ``potential`` in docs/RESULTS.md);
- ``potential``: the kill bonus with the exact potential-based shaping of Ng et al. (1999) at the
  learner's discount, ``gamma Phi(x_{t+1}) - Phi(x_t)`` with ``Phi = 0`` once the target is
  destroyed: ``(d_t - gamma d_{t+1}) / (v_max dt)``, or ``kill_bonus + d_t / (v_max dt)`` on the kill;
- ``paper``: the world's per-ally reward r^i of the step.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from policies.drone import observe
from policies.stack import Decision
from policies.supervision import Source
from policies.tracks import TrackArrays, TrackRows, index_rows
from sim_vehicles.compiled import kernel
from sim_vehicles.ticks import TickData

SOURCE_NAMES = {
    int(Source.NONE): "ai",
    int(Source.AI): "ai",
    int(Source.EXPERT): "expert",
    int(Source.OPERATOR): "operator",
}


@dataclass
class Transitions:
    """M per-drone samples of one tick."""

    drone: np.ndarray  # (M,) drone index (sysid - 1)
    obs: np.ndarray  # (M, D)
    act: np.ndarray  # (M, 3) network action space [u^SR, cos u^MA, sin u^MA]
    rew: np.ndarray  # (M,)
    next_obs: np.ndarray  # (M, D)
    done: np.ndarray  # (M,) bool
    source: np.ndarray  # (M,) Source of the motion command
    rel_m: np.ndarray  # (M, 2) relative position at t (what an expert grading the sample sees)
    target_vel_m_s: np.ndarray  # (M, 2)
    killed: np.ndarray  # (M,) bool: the target was destroyed (``done`` is also true at the trial's end)
    next_rel_m: np.ndarray  # (M, 2) the same track relative to the drone at t+1 (zeros after a kill)

    def __len__(self) -> int:
        return int(self.drone.shape[0])

    def select(self, rows: np.ndarray) -> Transitions:
        """The samples ``rows`` (bool or indices), in order."""
        return Transitions(**{k: getattr(self, k)[rows] for k in self.__dataclass_fields__})

    def source_names(self) -> np.ndarray:
        """The trial store's tags: ``operator``, ``expert`` or ``ai``."""
        return np.array([SOURCE_NAMES[int(s)] for s in self.source], dtype="<U8")


class Decided(NamedTuple):
    """What tick t's ``Decision`` says of each drone (N rows), as ``transition_rows`` reads it."""

    has_target: np.ndarray  # (N,) bool
    target_id: np.ndarray  # (N,) int64
    fired: np.ndarray  # (N,) bool
    rel_m: np.ndarray  # (N, 2) target - drone at t


class NextTick(NamedTuple):
    """What tick t+1 says of each drone and of the kills, as ``transition_rows`` reads it."""

    functional: np.ndarray  # (N,) bool
    pos_m: np.ndarray  # (N, 2)
    rewards: np.ndarray  # (N,) the world's r^i of the step (read with the paper's reward only; else empty)
    killed_ids: np.ndarray  # track ids the stack assessed destroyed at t+1
    neutralized_rose: bool  # the neutralization count rose from t to t+1


REWARD_KINDS = {"paper": 0, "shaped": 1, "potential": 2}


class RewardKnobs(NamedTuple):
    """The reward of the samples (the module's docstring)."""

    kind: int  # REWARD_KINDS: 0 the world's r^i, 1 shaped, 2 potential
    kill_bonus: float
    v_step_m: float  # v_max dt
    gamma: float  # the learner's discount (``potential``: gamma Phi' - Phi)


class Picked(NamedTuple):
    """``transition_rows``'s answer: one row per sample of tick t."""

    drone: np.ndarray  # (M,) int64 drone index
    killed: np.ndarray  # (M,) bool: its target was destroyed (a terminal sample)
    rel_m: np.ndarray  # (M, 2) the same track - the drone at t+1 (zeros after a kill)
    vel_m_s: np.ndarray  # (M, 2) that track's velocity at t+1 (zeros after a kill)
    reward: np.ndarray  # (M,)


@kernel("policies.kernels:transition_rows")
def transition_rows(decided: Decided, nxt: NextTick, tracks_next: TrackRows, reward: RewardKnobs) -> Picked:
    """The samples of tick t up to their observations: the drones with a target at t that are
    functional at t+1 whose track is still there at t+1 (``index_rows``), or was destroyed (its id
    among ``killed_ids``, or gone when the drone fired at t and the neutralization count rose);
    their target's position relative to them at t+1 and its velocity; their reward: shaped
    ``(d_t - d_{t+1}) / (v_max dt)`` or ``kill_bonus`` on a kill; potential ``(d_t - gamma d_{t+1})
    / (v_max dt)`` or ``kill_bonus + d_t / (v_max dt)`` on a kill (a destroyed target's potential is
    0); or the world's r^i."""
    i = np.flatnonzero(decided.has_target & nxt.functional).astype(np.int64)
    tid = decided.target_id[i]
    row = index_rows(tracks_next.ids, tid)
    assessed = (tid[:, None] == nxt.killed_ids[None, :]).any(axis=1)
    killed = assessed | ((row < 0) & decided.fired[i] & nxt.neutralized_rose)
    keep = (row >= 0) | killed
    i, row, killed = i[keep], row[keep], killed[keep]
    alive = row >= 0
    rel2, vel2 = np.zeros((i.shape[0], 2)), np.zeros((i.shape[0], 2))
    rel2[alive] = tracks_next.pos_m[row[alive]] - nxt.pos_m[i[alive]]
    vel2[alive] = tracks_next.vel_m_s[row[alive]]
    if reward.kind:
        rel_t = decided.rel_m[i]
        d1 = np.sqrt(rel_t[:, 0] * rel_t[:, 0] + rel_t[:, 1] * rel_t[:, 1])
        d2 = np.sqrt(rel2[:, 0] * rel2[:, 0] + rel2[:, 1] * rel2[:, 1])
        if reward.kind == 1:
            rew = np.where(killed, reward.kill_bonus, (d1 - d2) / reward.v_step_m)
        else:
            rew = np.where(killed, reward.kill_bonus + d1 / reward.v_step_m, (d1 - reward.gamma * d2) / reward.v_step_m)
    else:
        rew = nxt.rewards[i].astype(float)
    return Picked(drone=i, killed=killed, rel_m=rel2, vel_m_s=vel2, reward=rew)


def transitions(
    dec: Decision,
    neutralized_before: int,
    nxt: TickData,
    tracks_next: TrackArrays,
    killed_ids: np.ndarray,
    *,
    obs_velocity: bool,
    reward: str = "shaped",
    kill_bonus: float = 2.0,
    v_step_m: float = 10.0,
    gamma: float = 0.95,
) -> Transitions:
    """The samples of tick t from its ``Decision`` and tick t+1's data and (live) tracks."""
    n = dec.has_target.shape[0]
    kind = REWARD_KINDS[reward]
    if kind:
        ally_rewards = np.zeros(0)
    else:
        ally_rewards = np.ascontiguousarray(nxt.status.ally_rewards, dtype=float).reshape(-1)
    if (
        nxt.allies.functional.shape[0] != n
        or nxt.allies.pos_m.shape[0] != n
        or (not kind and ally_rewards.shape[0] != n)
    ):
        raise ValueError(f"transitions: a decision for {n} drones and tick data for {nxt.allies.functional.shape[0]}")
    f = np.ascontiguousarray
    picked = transition_rows(
        Decided(
            has_target=f(dec.has_target, dtype=bool),
            target_id=f(dec.target_id, dtype=np.int64),
            fired=f(dec.fired, dtype=bool),
            rel_m=f(dec.rel_m, dtype=float),
        ),
        NextTick(
            functional=f(nxt.allies.functional, dtype=bool),
            pos_m=f(nxt.allies.pos_m, dtype=float),
            rewards=ally_rewards,
            killed_ids=f(killed_ids, dtype=np.int64).reshape(-1),
            neutralized_rose=bool(nxt.status.neutralized > neutralized_before),
        ),
        tracks_next.rows,
        RewardKnobs(kind=kind, kill_bonus=float(kill_bonus), v_step_m=float(v_step_m), gamma=float(gamma)),
    )
    i, killed, rel2, vel2, rew = picked
    obs2 = observe(rel2, vel2 if obs_velocity else None)
    done = killed | (nxt.status.outcome in ("success", "defeat"))
    return Transitions(
        drone=i,
        obs=dec.obs[i],
        act=dec.action[i],
        rew=rew,
        next_obs=obs2,
        done=done,
        source=dec.motion_source[i],
        rel_m=dec.rel_m[i],
        target_vel_m_s=dec.target_vel_m_s[i],
        killed=killed,
        next_rel_m=rel2,
    )
