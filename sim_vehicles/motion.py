"""The drones' motion of one tick (paper Section V-A3 and V-B2): the readable forms of the world's
motion kernels (``sim_vehicles.kernels``, the same operations in the same order).

An ally i moves at the speed ratio u^SR (of v^max_SR) along the moving angle u^MA, independent of
its heading (a multirotor); the heading and the EO camera turn at their rates:

    p_{t+1}      = p_t + v^max_SR u^SR [cos u^MA, sin u^MA] dt
    phi_{t+1}    = wrap(phi_t + v^max_AS u^heading dt)
    phi^EO_{t+1} = clip(phi^EO_t + v^max_ASEO u^EO dt, -phi^max_EO, phi^max_EO)
    g_{t+1}      = 1(||p_{t+1} - p^GC|| <= r_GC)

The actions are first put in their domain (``sanitize``): u^SR in [0, 1], u^MA wrapped to
[-pi, pi), the rates in [-1, 1], the radar and effector flags on above 0.5, and NaN read as 0 /
off, so that a bad command can never corrupt the state. A non-functional ally does not move or turn. An enemy flies its commanded velocity (the scripted
attacker's, ``attacker.attacker``, or the red link's held to its top speed); a dead or grounded
one stays where it is. docs/model.md gives the choices made where the paper is silent.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from sim_vehicles.compiled import kernel
from sim_vehicles.geometry import norm2d, wrap_angle
from sim_vehicles.state import Actions, Allies, Enemies, ModelParams, TickInputs


class AllyMotion(NamedTuple):
    """The allies' kinematic state x_{t+1}."""

    pos_m: np.ndarray  # (N, 2)
    vel_m_s: np.ndarray  # (N, 2) velocity of the tick
    heading_rad: np.ndarray  # (N,)
    eo_rad: np.ndarray  # (N,)
    gcs_controlled: np.ndarray  # (N,) bool: within the ally GCS's range


class EnemyMotion(NamedTuple):
    """The enemies' positions x_{t+1}, and whether a functional one is in the restricted area."""

    pos_m: np.ndarray  # (E, 2)
    in_area: bool  # defeat(t + 1)


@kernel("sim_vehicles.kernels:sanitize")
def sanitize(actions: Actions) -> Actions:
    """``actions`` in their domain (arrays of one length, but ``gr_rate``): the rates clipped to
    [-1, 1] with NaN read as 0, the speed ratio at least +0, the moving angle wrapped (NaN and
    infinities read as 0), the flags ``> 0.5`` (bool)."""
    rates = np.array((actions.speed_ratio, actions.heading_rate, actions.eo_rate), dtype=float)
    np.clip(rates, -1.0, 1.0, out=rates)
    rates[rates != rates] = 0.0
    np.maximum(rates[0], 0.0, out=rates[0])  # -0.0 becomes +0.0
    with np.errstate(invalid="ignore"):  # an infinite angle wraps to NaN, read as 0
        angle = wrap_angle(actions.move_angle_rad)
    angle[angle != angle] = 0.0
    flags = np.array((actions.radar_on, actions.emp, actions.jam, actions.spoof, actions.hack), dtype=float) > 0.5
    gr = np.clip(np.asarray(actions.gr_rate, dtype=float), -1.0, 1.0)
    gr[gr != gr] = 0.0
    return Actions(
        speed_ratio=rates[0],
        move_angle_rad=angle,
        heading_rate=rates[1],
        eo_rate=rates[2],
        radar_on=flags[0],
        emp=flags[1],
        jam=flags[2],
        spoof=flags[3],
        hack=flags[4],
        gr_rate=gr,
    )


@kernel("sim_vehicles.kernels:move_allies")
def move_allies(allies: Allies, actions: Actions, inputs: TickInputs, params: ModelParams) -> AllyMotion:
    """The allies' motion of the tick on the sanitized ``actions`` (``inputs.cos_move`` and
    ``sin_move`` are numpy's cosine and sine of u^MA): only the functional allies of x_t move."""
    f = allies.functional
    speed = params.v_sr_max_m_s * actions.speed_ratio * f
    vel = np.stack((inputs.cos_move, inputs.sin_move), axis=1) * speed[:, None]
    pos = allies.pos_m + vel * params.dt_s
    heading = wrap_angle(allies.heading_rad + params.v_as_max_rad_s * actions.heading_rate * params.dt_s * f)
    eo = np.clip(
        allies.eo_rad + params.v_eo_max_rad_s * actions.eo_rate * params.dt_s * f, -params.eo_max_rad, params.eo_max_rad
    )
    return AllyMotion(
        pos_m=pos,
        vel_m_s=vel,
        heading_rad=heading,
        eo_rad=eo,
        gcs_controlled=norm2d(pos - allies.gcs_pos_m) <= params.r_gc_m,
    )


@kernel("sim_vehicles.kernels:move_enemies")
def move_enemies(enemies: Enemies, inputs: TickInputs, params: ModelParams) -> EnemyMotion:
    """The enemies' motion on their commanded velocity ``inputs.enemy_vel_m_s``, which is held in
    place to what each enemy can do (it is their velocity of the tick): a red-link command
    (``enemy_limited``) with NaN read as 0 and its speed held to the enemy's own, zero for the dead
    (``enemies.functional`` is f^ED_{t+1}) and the grounded (not launched by tick t)."""
    vel = inputs.enemy_vel_m_s
    if inputs.enemy_limited:
        vel[vel != vel] = 0.0
        norm = norm2d(vel)
        with np.errstate(invalid="ignore"):  # an infinite command: inf * 0 is NaN, as in the kernel
            vel *= (np.minimum(norm, enemies.speed_m_s) / np.maximum(norm, 1e-12))[:, None]
    vel[~(enemies.functional & (enemies.launch_tick <= inputs.tick))] = 0.0
    pos = enemies.pos_m + vel * params.dt_s
    in_area = enemies.functional & (norm2d(pos - params.p_ra_m) <= params.r_ra_m)
    return EnemyMotion(pos_m=pos, in_area=bool(in_area.any()))
