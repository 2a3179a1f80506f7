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
from typing import NamedTuple

import numpy as np

from policies.drone import (
    DroneRows,
    DroneRules,
    Engagement,
    Fire,
    Pointing,
    RuleKnobs,
    RuleParams,
    StationKnobs,
    from_command,
    observe_rows,
    rules_fire,
    rules_point,
    station_motion,
)
from policies.supervision import MotionLayers, Source, Supervisor, supervised_assignment, supervised_motion
from policies.tactics import ThreatParams
from policies.tactics_net import LearnedTactic, make_tactic
from policies.tracks import TrackArrays, TrackRows
from sim_vehicles.compiled import kernel
from sim_vehicles.geometry import wrap_angle
from sim_vehicles.params import WorldParams
from sim_vehicles.ticks import TickData
from sim_vehicles.world import AllyActions

_NO_ROWS = np.zeros((0, 2))  # the passes' (0, 2) rows: no command, no noise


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


class StackKnobs(NamedTuple):
    """What the stack's passes read of its parameters (``DecisionStack.knobs``)."""

    rules: RuleKnobs
    station: StationKnobs
    obs_velocity: bool  # the observation has the target's velocity


class Choices(NamedTuple):
    """The assignments proposed for a tick, per drone (N rows)."""

    ai_row: np.ndarray  # (N,) the tactics' track row, -1 none
    operator_target_id: np.ndarray  # (N,) the operator's standing order, -1 none (``OperatorOrders.target_id``)
    expert_on: np.ndarray  # (N,) bool: the expert flies the drone if it has a target


class Targets(NamedTuple):
    """The drones' targets (``target_rows``)."""

    has: np.ndarray  # (N,) bool: ok, with a target row
    rel_m: np.ndarray  # (N, 2) target track - drone (zeros without a target, and without tracks)
    vel_m_s: np.ndarray  # (N, 2) the target track's velocity
    target_id: np.ndarray  # (N,) int64, -1 none
    pursuers: np.ndarray  # (M,) the drones with a target, in order
    pursuer_rel_m: np.ndarray  # (M, 2) their rows of rel_m
    pursuer_vel_m_s: np.ndarray  # (M, 2)


class Front(NamedTuple):
    """``stack_front``'s answer: everything of the tick but the motion commands."""

    rows: np.ndarray  # (N,) the supervised assignment: track rows, -1 none
    assign_source: np.ndarray  # (N,) int8 Source
    targets: Targets
    obs_rows: np.ndarray  # (M, obs_dim) float32: the pursuers' observations, their tanh columns not yet filled
    scales: np.ndarray  # (3, M): the arguments of those columns' tanh
    station_motion: np.ndarray  # (N, 2) station keeping: the AI's motion of a drone without a target
    expert_on: np.ndarray  # (N,) bool: the expert flies it (``Choices.expert_on`` and a target)
    expert_drones: np.ndarray  # (E,) the rows of expert_on
    fire: Fire
    fired: np.ndarray  # (N,) bool: an effector fires
    fired_ids: np.ndarray  # the track ids fired on, in drone order
    pointing: Pointing


class Back(NamedTuple):
    """``stack_back``'s answer: the motion of every drone."""

    motion: np.ndarray  # (N, 2) supervised, clipped and wrapped (speed ratio, moving angle); 0 if not functional
    motion_source: np.ndarray  # (N,) int8 Source
    speed_ratio: np.ndarray  # (N,) the motion's columns, as the world's actions
    move_angle_rad: np.ndarray  # (N,)
    action: np.ndarray  # (N, 3) float32: ``from_command(motion)``
    obs: np.ndarray  # (N, obs_dim) float32: the pursuers' observations, zeros for the other drones


@kernel("policies.kernels:target_rows")
def target_rows(ok: np.ndarray, rows: np.ndarray, tracks: TrackRows, ally_pos_m: np.ndarray) -> Targets:
    """The targets of the drones ``ok`` with a row ``rows >= 0``: the target track's position less
    the drone's, its velocity and its id (zeros and -1 for the other drones, and for every drone
    when there are no tracks: an operator's order may claim a row then), and those drones' rows."""
    n = ok.shape[0]
    has = ok & (rows >= 0)
    rel, vel, target_id = np.zeros((n, 2)), np.zeros((n, 2)), np.full(n, -1, dtype=np.int64)
    if tracks.ids.shape[0]:
        r = rows[has]
        rel[has] = tracks.pos_m[r] - ally_pos_m[has]
        vel[has] = tracks.vel_m_s[r]
        target_id[has] = tracks.ids[r]
    pursuers = np.flatnonzero(has).astype(np.int64)
    return Targets(
        has=has,
        rel_m=rel,
        vel_m_s=vel,
        target_id=target_id,
        pursuers=pursuers,
        pursuer_rel_m=rel[pursuers],
        pursuer_vel_m_s=vel[pursuers],
    )


@kernel("policies.kernels:stack_front")
def stack_front(
    drones: DroneRows, choices: Choices, tracks: TrackRows, engagement: Engagement, knobs: StackKnobs
) -> Front:
    """``DecisionStack.act`` from the tactics' rows up to the motion commands: the supervision of
    the assignment, the targets, the pursuers' observations up to their ``tanh``, the station
    keeping, the drones the expert flies, and the effectors and the pointing of the drone rules
    (``engagement`` updated in place)."""
    n = drones.ok.shape[0]
    rows, assign_source = supervised_assignment(choices.ai_row, choices.operator_target_id, tracks.ids)
    targets = target_rows(drones.ok, rows, tracks, drones.pos_m)
    obs_rows, scales = observe_rows(targets.pursuer_rel_m, targets.pursuer_vel_m_s, knobs.obs_velocity)
    expert_on = choices.expert_on & targets.has
    fire = rules_fire(drones, rows, np.ones(n, dtype=bool), tracks, engagement, knobs.rules)
    fired = fire.emp | fire.link | fire.spoof
    pointing = rules_point(np.arctan2(fire.rel_m[:, 1], fire.rel_m[:, 0]), drones, fire.has, knobs.rules)
    return Front(
        rows=rows,
        assign_source=assign_source,
        targets=targets,
        obs_rows=obs_rows,
        scales=scales,
        station_motion=station_motion(drones.pos_m, knobs.station),
        expert_on=expert_on,
        expert_drones=np.flatnonzero(expert_on).astype(np.int64),
        fire=fire,
        fired=fired,
        fired_ids=targets.target_id[fired],
        pointing=pointing,
    )


@kernel("policies.kernels:stack_back")
def stack_back(
    layers: MotionLayers,
    pursuers: np.ndarray,
    ai_command: np.ndarray,
    noise: np.ndarray,
    functional: np.ndarray,
    obs_rows: np.ndarray,
) -> Back:
    """``DecisionStack.act`` after the commands' sources: the AI's commands ``ai_command`` of the
    drones ``pursuers`` (plus the exploration ``noise`` (N, 2), unless it has no rows) over the
    station keeping ``layers.ai`` (written in place); the supervision of the motion; the speed
    ratio clipped to [0, 1], the angle wrapped to [-pi, pi), nothing for a drone that is not
    functional; the network's action rows; the observation of every drone (``obs_rows`` for the
    pursuers, zeros for the others)."""
    layers.ai[pursuers] = ai_command + noise[pursuers] if noise.shape[0] else ai_command
    motion, motion_source = supervised_motion(layers)
    motion[:, 0] = np.clip(motion[:, 0], 0.0, 1.0)
    motion[:, 1] = wrap_angle(motion[:, 1])
    motion[~functional] = 0.0
    obs = np.zeros((motion.shape[0], obs_rows.shape[1]), dtype=np.float32)
    obs[pursuers] = obs_rows
    return Back(
        motion=motion,
        motion_source=motion_source,
        speed_ratio=motion[:, 0].copy(),
        move_angle_rad=motion[:, 1].copy(),
        action=from_command(motion),
        obs=obs,
    )


class DecisionStack:
    """Supervision > tactics > drone layer for one team of drones."""

    def __init__(
        self,
        params: WorldParams,
        ai,
        *,
        tactic: str | LearnedTactic = "threat",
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
        self.tactic = tactic if isinstance(tactic, LearnedTactic) else make_tactic(tactic, params, threat)
        rules = rules if rules is not None else RuleParams(fire_range_m=params.r_n_m)
        self.rules = DroneRules(rules, params.v_as_max_rad_s, params.v_eo_max_rad_s, params.eo_max_rad, params.dt_s)
        station = StationKnobs(
            station_m=np.ascontiguousarray(params.p_gc_m, dtype=float).reshape(2),
            radius_m=float(rules.station_radius_m),
            v_max_m_s=float(params.v_sr_max_m_s),
            dt_s=float(params.dt_s),
        )
        self.knobs = StackKnobs(rules=self.rules.knobs, station=station, obs_velocity=bool(obs_velocity))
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

        # tactics; then one pass to the commands' sources (``stack_front``; each array it reads is
        # shaped to its drones or tracks here: a wrong length is a ValueError, not a read past the end)
        ai_rows = self.tactic.assign(allies.pos_m, ok, tracks)
        f = np.ascontiguousarray
        drones = DroneRows(
            pos_m=f(allies.pos_m, dtype=float).reshape(n, 2),
            heading_rad=f(allies.heading_rad, dtype=float).reshape(n),
            eo_rad=f(allies.eo_rad, dtype=float).reshape(n),
            ok=f(ok, dtype=bool).reshape(n),
            functional=f(allies.functional, dtype=bool).reshape(n),
        )
        choices = Choices(
            ai_row=f(ai_rows, dtype=np.int64).reshape(n),
            operator_target_id=orders.target_id,
            expert_on=f(expert_on, dtype=bool).reshape(n) if with_expert else np.zeros(n, dtype=bool),
        )
        front = stack_front(drones, choices, tracks.rows, self.rules.counters(n), self.knobs)
        targets = front.targets
        self._fired_ids = front.fired_ids

        # the command sources: the AI on the drones with a target, the expert on those it flies
        cmd, m = _NO_ROWS, targets.pursuers.shape[0]
        if m:
            obs_rows = front.obs_rows
            obs_rows[:, 2:5] = np.tanh(front.scales).T
            if getattr(self.ai, "obs_velocity", None) == self.obs_velocity and hasattr(self.ai, "act_observed"):
                cmd = self.ai.act_observed(obs_rows)  # the actor's own observation: computed once
            else:
                cmd = self.ai.act(targets.pursuer_rel_m, targets.pursuer_vel_m_s)
            cmd = f(cmd, dtype=float).reshape(m, 2)
        expert_motion = np.zeros((n, 2))
        e = front.expert_drones
        if e.size:
            expert_motion[e] = self.expert.act(targets.rel_m[e], targets.vel_m_s[e])
        layers = MotionLayers(
            ai=front.station_motion,
            ai_on=drones.ok,
            expert=expert_motion,
            expert_on=front.expert_on,
            operator=orders.motion,
            operator_on=orders.motion_on,
        )
        noise_rows = f(noise, dtype=float).reshape(n, 2) if noise is not None else _NO_ROWS
        back = stack_back(layers, targets.pursuers, cmd, noise_rows, drones.functional, front.obs_rows)
        fire, pointing = front.fire, front.pointing
        actions = AllyActions(
            speed_ratio=back.speed_ratio,
            move_angle_rad=back.move_angle_rad,
            heading_rate=pointing.heading_rate,
            eo_rate=pointing.eo_rate,
            radar_on=np.ones(n, dtype=bool),
            emp=fire.emp,
            jam=fire.link,
            spoof=fire.spoof,
            hack=fire.link.copy(),
            gr_rate=np.ones(len(p.p_gr_m)),
        )
        decision = Decision(
            target_id=targets.target_id,
            assign_source=front.assign_source,
            rel_m=targets.rel_m,
            target_vel_m_s=targets.vel_m_s,
            obs=back.obs,
            motion=back.motion,
            action=back.action,
            motion_source=back.motion_source,
            has_target=targets.has,
            fired=front.fired,
            killed_ids=killed,
        )
        return actions, decision


__all__ = ["Decision", "DecisionStack", "Source"]
