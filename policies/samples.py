"""Per-drone samples (x, u, r, x', done, source) from two consecutive ticks of the decision stack.

The learner fills its buffers with these, and the live GCS records the same rows in the trial
store (``gcs.store.TrialRecorder.add_samples``), so that demonstrations recorded at the console
have exactly the learner's encoding and reward. A drone contributes a sample for tick t when it
had a target at t and is still functional at t+1; the next observation is relative to the *same*
track at t+1. When that track was destroyed (assessed by the stack, or gone right after this
drone fired while the neutralization count rose) the sample is terminal with the kill bonus; a
track that vanished otherwise gives no sample.

Reward (``shaped``, see docs/learning.md): progress toward the target in units of one tick at top
speed, ``(d_t - d_{t+1}) / (v_max dt)``, or ``kill_bonus`` on the kill. ``paper``: the world's
per-ally reward r^i of the step.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim_vehicles.ticks import TickData
from policies import kernels
from policies.drone import observe
from policies.stack import Decision
from policies.supervision import Source
from policies.tracks import TrackArrays

SOURCE_NAMES = {int(Source.NONE): "ai", int(Source.AI): "ai", int(Source.EXPERT): "expert", int(Source.OPERATOR): "operator"}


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

    def __len__(self) -> int:
        return int(self.drone.shape[0])

    def source_names(self) -> np.ndarray:
        """The trial store's tags: ``operator``, ``expert`` or ``ai``."""
        return np.array([SOURCE_NAMES[int(s)] for s in self.source], dtype="<U8")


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
) -> Transitions:
    """The samples of tick t from its ``Decision`` and tick t+1's data and (live) tracks."""
    # compiled (policies.kernels.transition_rows): the array code's arithmetic, the reference of
    # tests/policies/test_kernels.py; numpy's tanh in ``observe``
    k = len(tracks_next)
    n = dec.has_target.shape[0]
    if reward == "shaped":
        ally_rewards = np.zeros(0)
    else:
        ally_rewards = np.ascontiguousarray(nxt.status.ally_rewards, dtype=float).reshape(-1)
    if nxt.allies.functional.shape[0] != n or nxt.allies.pos_m.shape[0] != n or (
            reward != "shaped" and ally_rewards.shape[0] != n):
        raise ValueError(f"transitions: a decision for {n} drones and tick data for {nxt.allies.functional.shape[0]}")
    i, killed, rel2, vel2, rew = kernels.transition_rows(
        np.ascontiguousarray(dec.has_target, dtype=bool), np.ascontiguousarray(nxt.allies.functional, dtype=bool),
        np.ascontiguousarray(dec.target_id, dtype=np.int64), np.ascontiguousarray(dec.fired, dtype=bool),
        np.ascontiguousarray(dec.rel_m, dtype=float), np.ascontiguousarray(tracks_next.ids, dtype=np.int64),
        np.ascontiguousarray(tracks_next.pos_m, dtype=float).reshape(k, 2),
        np.ascontiguousarray(tracks_next.vel_m_s, dtype=float).reshape(k, 2),
        np.ascontiguousarray(nxt.allies.pos_m, dtype=float), np.ascontiguousarray(killed_ids, dtype=np.int64).reshape(-1),
        bool(nxt.status.neutralized > neutralized_before), reward == "shaped", float(kill_bonus), float(v_step_m),
        ally_rewards)
    obs2 = observe(rel2, vel2 if obs_velocity else None)
    done = killed | (nxt.status.outcome in ("success", "defeat"))
    return Transitions(
        drone=i, obs=dec.obs[i], act=dec.action[i], rew=rew, next_obs=obs2, done=done,
        source=dec.motion_source[i], rel_m=dec.rel_m[i], target_vel_m_s=dec.target_vel_m_s[i],
    )
