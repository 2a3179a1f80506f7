"""The reward r(x_t, u_t) and the neutralizations of one tick (paper Section V-D and V-B2): the
readable forms of the world's reward kernels (``sim_vehicles.kernels``, the same operations in the
same order, a row of the reward summed as numpy sums it).

With w_ij = f_i f_j l_j (both functional, the enemy's payload l_j as its weight):

    r_tracking       = - sum_j w_ij tanh(||p_i - p_j||_1 / s) - f_i tanh(|u^MA_i| + |u^SR_i|)
    r_neutralization =   sum_j w_ij u_ij 1(||p_i - p_j||_2 <= r_N)
    u_ij = f_i (EMP_i or (GPSS_i and not immune_j) or ((EJ_i or EH_i) and g^ED_j))

An enemy is hit (f^ED_{t+1} = 0) when some functional ally's effective effector has it within
r_N, and lost with its link when it is GCS-controlled and farther than r_EGCS from its GCS; both
are judged on x_t. The two tanh stay numpy's (``TickInputs``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from sim_vehicles.compiled import kernel
from sim_vehicles.geometry import norm2d
from sim_vehicles.state import Actions, Allies, Enemies, ModelParams, TickInputs


class Reward(NamedTuple):
    """The tick's reward per ally and what it neutralized."""

    ally_rewards: np.ndarray  # (N,) r_tracking + r_neutralization of each ally
    hit: np.ndarray  # (E,) bool: neutralized by an effector
    out_of_link: np.ndarray  # (E,) bool: lost with its GCS's link


@kernel("sim_vehicles.kernels:track_distances")
def track_distances(ally_pos_m: np.ndarray, enemy_pos_m: np.ndarray, tanh_scale_m: float) -> np.ndarray:
    """``||p_i - p_j||_1 / s`` of every (ally, enemy) pair: the argument of r_tracking's tanh."""
    dx = ally_pos_m[:, 0, None] - enemy_pos_m[None, :, 0]
    dy = ally_pos_m[:, 1, None] - enemy_pos_m[None, :, 1]
    return (np.abs(dx) + np.abs(dy)) / tanh_scale_m


@kernel("sim_vehicles.kernels:reward")
def reward(allies: Allies, enemies: Enemies, actions: Actions, inputs: TickInputs, params: ModelParams) -> Reward:
    """r(x_t, u_t) of every ally and the enemies it neutralizes, on the sanitized ``actions`` (the
    EMP of the functional allies only); ``inputs.tanh_track`` and ``tanh_control`` are numpy's
    tanh of ``track_distances`` and of ``|u^MA| + |u^SR|``."""
    f_a, f_e = allies.functional, enemies.functional
    dx = allies.pos_m[:, 0, None] - enemies.pos_m[None, :, 0]
    dy = allies.pos_m[:, 1, None] - enemies.pos_m[None, :, 1]
    weight = (f_a[:, None] & f_e[None, :]) * enemies.payload[None, :]  # w_ij
    effective = (
        actions.emp[:, None]
        | (actions.spoof[:, None] & ~enemies.spoof_immune[None, :])
        | ((actions.jam | actions.hack)[:, None] & enemies.gcs_controlled[None, :])
    )
    u_ij = effective & f_a[:, None]
    in_range = np.hypot(dx, dy) <= params.r_n_m
    r_track = -(weight * inputs.tanh_track).sum(axis=1)
    r_track -= f_a * inputs.tanh_control
    r_neut = (weight * (u_ij & in_range)).sum(axis=1)
    hit = (u_ij & in_range).any(axis=0) & f_e
    out_of_link = enemies.gcs_controlled & f_e & (norm2d(enemies.pos_m - enemies.gcs_pos_m) > params.r_egcs_m)
    return Reward(ally_rewards=r_track + r_neut, hit=hit, out_of_link=out_of_link)
