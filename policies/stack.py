"""The per-tick decision of the GCS: supervision > tactics > drone layer, as one reusable object.

``DecisionStack.act(tick_data, tracks)`` turns what the link delivered (ally telemetry, status)
and the current enemy tracks into the ally commands of this tick, and reports in a ``Decision``
who decided what (``policies.supervision.Source`` per drone, for the assignment and the motion).
Training (``policies.learner``), evaluation and the live GCS application all call this same
object; only the command sources plugged into it differ:

- ``ai``: the drone layer's actor (or any policy with ``act(rel_m, target_vel_m_s)``);
- ``expert``: a pseudo-human, used on the drones named by ``expert_on`` (the learner's
  action advice, or a console's "let the expert fly these");
- ``supervisor``: the operator's standing orders (assignment and motion), highest priority.

A drone whose link is down (no heartbeat) gets no target, unless ``require_link_up=False``:
headless lockstep runs (training, evaluation) use that, because over MAVLink a vehicle's first
heartbeat of a trial arrives at a wall-clock moment, and the decisions must not depend on it.

Battle damage assessment: when the status reports more enemies neutralized than before and no
more drones fired than the increase, the tracks those drones fired on are taken as destroyed
and ignored from then on (their tracks may coast in the tracker for a few ticks).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim_vehicles.ticks import TickData
from policies import kernels
from policies.drone import DroneRules, RuleParams
from policies.supervision import Source, Supervisor
from policies.tactics import Tactic, ThreatParams
from policies.tracks import TrackArrays
from sim_vehicles.params import WorldParams
from sim_vehicles.world import AllyActions

_NO_ROWS = np.zeros((0, 2))  # the kernels' (0, 2) rows: no command, no noise


@dataclass
class Decision:
    """What the stack decided this tick, per drone (N rows), for learners, recorders and consoles."""

    target_id: np.ndarray  # (N,) track id pursued, -1 none
    assign_source: np.ndarray  # (N,) Source of the assignment
    rel_m: np.ndarray  # (N, 2) target track position - drone position (0 without target)
    target_vel_m_s: np.ndarray  # (N, 2)
    obs: np.ndarray  # (N, obs_dim) drone-layer observation (0 rows without target)
    motion: np.ndarray  # (N, 2) commanded (speed ratio, moving angle)
    action: np.ndarray  # (N, 3) the same in the network's action space
    motion_source: np.ndarray  # (N,) Source of the motion
    has_target: np.ndarray  # (N,) bool: functional, commandable, with a target
    fired: np.ndarray  # (N,) bool: an effector fired this tick
    killed_ids: np.ndarray  # track ids assessed destroyed at this tick (by last tick's fire)


class DecisionStack:
    """Supervision > tactics > drone layer for one team of drones."""

    def __init__(
        self,
        params: WorldParams,
        ai,
        *,
        tactic: str = "threat",
        expert=None,
        supervisor: Supervisor | None = None,
        rules: RuleParams | None = None,
        obs_velocity: bool = False,
        threat: ThreatParams = ThreatParams(),
        require_link_up: bool = True,
    ) -> None:
        self.params = params
        self.require_link_up = require_link_up
        self.ai = ai
        self.expert = expert
        self.supervisor = supervisor if supervisor is not None else Supervisor()
        self.obs_velocity = obs_velocity
        self.tactic = Tactic(tactic, params.v_sr_max_m_s, params.p_ra_m, params.r_ra_m, threat)
        rules = rules if rules is not None else RuleParams(fire_range_m=params.r_n_m)
        self.rules = DroneRules(rules, params.v_as_max_rad_s, params.v_eo_max_rad_s, params.eo_max_rad, params.dt_s)
        self.reset()

    def reset(self) -> None:
        """A new trial: forget assignments, engagement counters, destroyed tracks, operator orders."""
        self.tactic.reset()
        self.rules.reset()
        self.dead_ids: set[int] = set()
        self._neutralized = 0
        self._fired_ids = np.zeros(0, dtype=np.int64)
        self.supervisor.clear(0)

    def _assess(self, neutralized: int) -> np.ndarray:
        gained = neutralized - self._neutralized
        self._neutralized = neutralized
        if gained <= 0:  # the common tick: nothing to assess
            return np.zeros(0, dtype=np.int64)
        fired = np.unique(self._fired_ids)
        if gained > 0 and 0 < fired.size <= gained:
            self.dead_ids.update(int(i) for i in fired)
            return fired
        return np.zeros(0, dtype=np.int64)

    def live_tracks(self, tracks: TrackArrays) -> TrackArrays:
        if not self.dead_ids or len(tracks) == 0:
            return tracks
        dead_ids = np.fromiter(self.dead_ids, dtype=np.int64)
        live = ~(tracks.ids[:, None] == dead_ids[None, :]).any(axis=1)  # np.isin's answer, at a few ids' cost
        return tracks if live.all() else tracks.select(live)

    def act(
        self,
        tick: TickData,
        tracks: TrackArrays,
        *,
        expert_on: np.ndarray | None = None,
        noise: np.ndarray | None = None,
    ) -> tuple[AllyActions, Decision]:
        """The commands of this tick. ``expert_on`` (N,) bool: drones the expert flies;
        ``noise`` (N, 2): exploration noise added to the AI's (speed ratio, angle)."""
        p = self.params
        allies = tick.allies
        n = len(allies)
        sup = self.supervisor
        if sup.orders.target_id.shape[0] != n:
            sup.resize(n)
        sup.expire(tick.t_s)
        orders = sup.orders
        killed = self._assess(tick.status.neutralized)
        tracks = self.live_tracks(tracks)
        ok = allies.functional & allies.link_up if self.require_link_up else allies.functional.copy()
        with_expert = self.expert is not None and expert_on is not None

        # tactics; then, compiled (kernels.stack_front): the supervision of the assignment, the
        # targets, the station keeping, the observation up to its tanh, the effectors, the pointing
        # (the passes read their arrays unchecked: each is shaped to its drones or tracks here)
        ai_rows = self.tactic.assign(allies.pos_m, ok, tracks)
        f, k = np.ascontiguousarray, len(tracks)
        rules = self.rules
        engaged, engaged_id = rules.counters(n)
        (rows, assign_src, has, rel, vel, target_id, idx, rel_i, vel_i, obs_rows, scales, motion, exp_on, e_idx, emp,
         link, spoof, fired, self._fired_ids, heading_rate, eo_rate) = kernels.stack_front(
            f(ok, dtype=bool).reshape(n), f(ai_rows, dtype=np.int64).reshape(n), orders.target_id, f(tracks.pos_m, dtype=float).reshape(k, 2),
            f(tracks.vel_m_s, dtype=float).reshape(k, 2), f(tracks.ids, dtype=np.int64), f(tracks.std(), dtype=float).reshape(k),
            f(tracks.gcs_controlled, dtype=bool).reshape(k), f(allies.pos_m, dtype=float).reshape(n, 2),
            f(allies.heading_rad, dtype=float).reshape(n), f(allies.eo_rad, dtype=float).reshape(n),
            f(expert_on, dtype=bool).reshape(n) if with_expert else np.zeros(n, dtype=bool), f(p.p_gc_m, dtype=float).reshape(2),
            float(rules.prm.station_radius_m), float(p.v_sr_max_m_s), float(p.dt_s), self.obs_velocity, engaged,
            engaged_id, float(rules.prm.fire_range_m), float(rules.prm.fire_sigmas), float(rules.prm.fire_margin_max_m),
            int(rules.prm.escalate_ticks), int(rules.prm.emp_ticks), rules.v_as * rules.dt, rules.v_eo * rules.dt,
            float(rules.eo_max))

        # the command sources: the AI on the drones with a target, the expert on those it flies
        cmd = _NO_ROWS
        if idx.size:
            obs_rows[:, 2:5] = np.tanh(scales).T
            if getattr(self.ai, "obs_velocity", None) == self.obs_velocity and hasattr(self.ai, "act_observed"):
                cmd = self.ai.act_observed(obs_rows)  # the actor's own observation: computed once
            else:
                cmd = self.ai.act(rel_i, vel_i)
            cmd = f(cmd, dtype=float).reshape(idx.size, 2)
        expert_motion = np.zeros((n, 2))
        if e_idx.size:
            expert_motion[e_idx] = self.expert.act(rel[e_idx], vel[e_idx])
        with_noise = noise is not None
        # compiled (kernels.stack_back): the supervision of the motion, its clipping, the actions
        motion, motion_src, speed, angle, action, obs = kernels.stack_back(
            motion, idx, cmd, f(noise, dtype=float).reshape(n, 2) if with_noise else _NO_ROWS, with_noise, ok, exp_on,
            expert_motion, orders.motion, orders.motion_on, f(allies.functional, dtype=bool).reshape(n), obs_rows,
            7 if self.obs_velocity else 5)
        actions = AllyActions(
            speed_ratio=speed, move_angle_rad=angle, heading_rate=heading_rate, eo_rate=eo_rate,
            radar_on=np.ones(n, dtype=bool), emp=emp, jam=link, spoof=spoof, hack=link.copy(),
            gr_rate=np.ones(len(p.p_gr_m)),
        )
        decision = Decision(
            target_id=target_id, assign_source=assign_src, rel_m=rel, target_vel_m_s=vel, obs=obs,
            motion=motion, action=action, motion_source=motion_src, has_target=has,
            fired=fired, killed_ids=killed,
        )
        return actions, decision


__all__ = ["Decision", "DecisionStack", "Source"]
