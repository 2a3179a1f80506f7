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

from gcs.link.base import TickData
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
    i = np.flatnonzero(dec.has_target & nxt.allies.functional)
    tid = dec.target_id[i]
    row = tracks_next.index_of(tid)
    assessed = np.isin(tid, killed_ids) if len(killed_ids) else np.zeros(tid.shape, dtype=bool)  # mostly none
    killed = assessed | ((row < 0) & dec.fired[i] & (nxt.status.neutralized > neutralized_before))
    keep = (row >= 0) | killed
    i, row, killed = i[keep], row[keep], killed[keep]
    rel2 = np.zeros((i.size, 2))
    vel2 = np.zeros((i.size, 2))
    alive = row >= 0
    rel2[alive] = tracks_next.pos_m[row[alive]] - nxt.allies.pos_m[i[alive]]
    vel2[alive] = tracks_next.vel_m_s[row[alive]]
    obs2 = observe(rel2, vel2 if obs_velocity else None)
    if reward == "shaped":
        d1 = np.linalg.norm(dec.rel_m[i], axis=1)
        d2 = np.where(alive, np.linalg.norm(rel2, axis=1), 0.0)
        rew = np.where(killed, kill_bonus, (d1 - d2) / v_step_m)
    else:
        rew = np.asarray(nxt.status.ally_rewards, dtype=float)[i]
    done = killed | (nxt.status.outcome in ("success", "defeat"))
    return Transitions(
        drone=i, obs=dec.obs[i], act=dec.action[i], rew=rew, next_obs=obs2, done=done,
        source=dec.motion_source[i], rel_m=dec.rel_m[i], target_vel_m_s=dec.target_vel_m_s[i],
    )
