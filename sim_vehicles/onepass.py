"""``World.step`` in two passes, when no ally is out of its GCS's range (nothing to recall): the
readable forms of the kernels ``step_actions`` and ``step_motion`` (``sim_vehicles.kernels``, which
fuse the loops of their parts into one pass each).

A tick is ``step_actions`` (the scripted attacker's command on x_t, the actions in their domain,
the EMP of the functional allies, the arguments of the reward's two tanh), then numpy (the tanh, the moving angles' cosines and sines,
the EMP's draw), then ``step_motion``: the reward and the neutralizations on x_t
(``reward.reward``), the allies and enemies left functional, the motion of the allies, the ground
radars and the enemies (``motion``), and the sensors' scene of x_{t+1} (``sensors.sensor_state``).
Each is the composition of its parts' references, so the one-pass step is the general step.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from sim_vehicles.attacker import AttackPlan, attacker
from sim_vehicles.compiled import kernel
from sim_vehicles.geometry import wrap_angle
from sim_vehicles.motion import move_allies, move_enemies, sanitize
from sim_vehicles.reward import reward, track_distances
from sim_vehicles.sensors import SensorState, sensor_state
from sim_vehicles.state import Actions, Allies, Enemies, GroundRadars, ModelParams, TickInputs


class ActionTerms(NamedTuple):
    """The scripted attacker's command, the tick's actions in their domain, and the arguments of
    the reward's tanh."""

    attacker_vel_m_s: np.ndarray  # (E, 2) ``attacker.attacker`` on x_t
    actions: Actions  # sanitized, the EMP of the functional allies only
    track_arg: np.ndarray  # (N, E) ||p_i - p_j||_1 / s
    control_arg: np.ndarray  # (N,) |u^MA| + |u^SR|
    emp_fired: np.ndarray  # (K,) int64: the allies firing their EMP (each draws its destruction)


class StepMotion(NamedTuple):
    """What ``step_motion`` makes of x_t and u_t: the reward and the neutralizations, then x_{t+1}
    and its scene."""

    reward: float  # the team reward: the sum of ``ally_rewards`` (as numpy sums it)
    ally_rewards: np.ndarray  # (N,)
    neutralized: np.ndarray  # (K,) int64: the enemies an effector neutralized
    lost_link: np.ndarray  # (L,) int64: the enemies lost with their GCS's link
    enemy_functional: np.ndarray  # (E,) f^ED_{t+1}
    any_enemy: bool  # some enemy is functional
    enemy_pos_m: np.ndarray  # (E, 2)
    in_area: bool  # a functional enemy is in the restricted area
    ally_functional: np.ndarray  # (N,) f_{t+1}: the EMP's destroyed no longer functional
    emp_used: np.ndarray  # (N,)
    ally_pos_m: np.ndarray  # (N, 2)
    ally_vel_m_s: np.ndarray  # (N, 2)
    heading_rad: np.ndarray  # (N,)
    eo_rad: np.ndarray  # (N,)
    gcs_controlled: np.ndarray  # (N,)
    gr_heading_rad: np.ndarray  # (G,)
    scene: SensorState  # what the sensors look at in x_{t+1}


@kernel("sim_vehicles.kernels:step_actions")
def step_actions(
    actions: Actions, allies: Allies, enemies: Enemies, tick: int, plan: AttackPlan, params: ModelParams
) -> ActionTerms:
    """``World.step`` up to its first numpy functions: the scripted attacker's command of tick
    ``tick`` (which the tick uses unless the red link brings one), ``sanitize``, the EMP of the
    functional allies alone, ``track_distances`` and the argument ``|u^MA| + |u^SR|`` of the
    control term."""
    act = sanitize.reference(actions)
    act = act._replace(emp=act.emp & allies.functional)
    return ActionTerms(
        attacker_vel_m_s=attacker.reference(enemies, allies, tick, plan),
        actions=act,
        track_arg=track_distances.reference(allies.pos_m, enemies.pos_m, params.tanh_scale_m),
        control_arg=np.abs(act.move_angle_rad) + np.abs(act.speed_ratio),
        emp_fired=np.flatnonzero(act.emp),
    )


@kernel("sim_vehicles.kernels:step_motion")
def step_motion(
    allies: Allies, enemies: Enemies, radars: GroundRadars, actions: Actions, inputs: TickInputs, params: ModelParams
) -> StepMotion:
    """``World.step`` from numpy's tanh, cosine and sine on (``inputs``), with the sanitized
    ``actions`` of ``step_actions``: ``reward``, the enemies left functional and the allies (the
    EMP's ``inputs.destroyed`` no longer functional), ``move_allies`` (the functional allies of
    x_t move), the ground radars' headings, ``move_enemies`` (``inputs.enemy_vel_m_s`` held in
    place) and ``sensor_state`` of tick ``inputs.tick + 1``."""
    r = reward.reference(allies, enemies, actions, inputs, params)
    enemy_functional = enemies.functional & ~r.hit & ~r.out_of_link
    ally_functional = allies.functional.copy()
    ally_functional[inputs.destroyed] = False
    moved = move_allies.reference(allies, actions, inputs, params)
    gr_heading = wrap_angle(radars.heading_rad + params.v_gr_max_rad_s * actions.gr_rate * params.dt_s)
    enemies = enemies._replace(functional=enemy_functional)
    flown = move_enemies.reference(enemies, inputs, params)
    allies = allies._replace(
        pos_m=moved.pos_m,
        heading_rad=moved.heading_rad,
        eo_rad=moved.eo_rad,
        functional=ally_functional,
        radar_on=actions.radar_on,
    )
    scene = sensor_state.reference(
        radars._replace(heading_rad=gr_heading), allies, enemies._replace(pos_m=flown.pos_m), inputs.tick + 1
    )
    return StepMotion(
        reward=float(r.ally_rewards.sum()),
        ally_rewards=r.ally_rewards,
        neutralized=np.flatnonzero(r.hit),
        lost_link=np.flatnonzero(r.out_of_link),
        enemy_functional=enemy_functional,
        any_enemy=bool(enemy_functional.any()),
        enemy_pos_m=flown.pos_m,
        in_area=flown.in_area,
        ally_functional=ally_functional,
        emp_used=allies.emp_used | actions.emp,
        ally_pos_m=moved.pos_m,
        ally_vel_m_s=moved.vel_m_s,
        heading_rad=moved.heading_rad,
        eo_rad=moved.eo_rad,
        gcs_controlled=moved.gcs_controlled,
        gr_heading_rad=gr_heading,
        scene=scene,
    )
