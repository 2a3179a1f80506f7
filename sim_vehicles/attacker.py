"""The enemy's side: initial enemy configuration and the scripted attacker (the enemy GCS).

Enemies fly straight to the restricted area at their own speed. The attack plan decides when
they launch (``direct``: all at once; ``staggered``: random launch delays) and, in the ``decoy``
plan, gives a few enemies the decoy role: they fly to a stand-off distance from the area,
loiter there, and flee straight away from any ally that comes within ``evade_range_m``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim_vehicles.geometry import norm2d
from sim_vehicles.params import WorldParams
from sim_vehicles.scenario import EnemySpec

ROLE_THREAT, ROLE_DECOY = 0, 1


@dataclass
class EnemyState:
    """Truth state of the enemy drones (paper Section V-B2), one row per enemy."""

    pos_m: np.ndarray  # (E, 2) p^ED
    payload: np.ndarray  # (E,) l^ED in {0, 1, 2, 3}
    gcs_controlled: np.ndarray  # (E,) g^ED
    gcs_pos_m: np.ndarray  # (E, 2) p^EGCS of the enemy's GCS (NaN when pre-programmed)
    functional: np.ndarray  # (E,) f^ED
    speed_m_s: np.ndarray  # (E,)
    launch_tick: np.ndarray  # (E,) first tick the enemy flies
    role: np.ndarray  # (E,) ROLE_THREAT | ROLE_DECOY
    spoof_immune: np.ndarray  # (E,) ignores GPS spoofing
    vel_m_s: np.ndarray  # (E, 2) last velocity
    gcs_sites_m: np.ndarray  # (G, 2) every enemy GCS


def _unit(angle: np.ndarray) -> np.ndarray:
    return np.stack((np.cos(angle), np.sin(angle)), axis=-1)


def spawn_enemies(rng: np.random.Generator, spec: EnemySpec, params: WorldParams) -> EnemyState:
    """Draw the enemies of one trial from the scenario's distributions."""
    p_ra = np.asarray(params.p_ra_m, dtype=float)
    n = int(rng.integers(spec.count[0], spec.count[1] + 1))
    bearing = rng.uniform(*spec.spawn_bearing_rad, size=n)
    dist = rng.uniform(*spec.spawn_distance_m, size=n)
    speed = rng.uniform(*spec.speed_m_s, size=n)
    payload = rng.choice(4, size=n, p=np.asarray(spec.payload_probs) / sum(spec.payload_probs))
    controlled = rng.random(n) < spec.gcs_controlled_prob
    immune = rng.random(n) < spec.spoof_immune_prob
    role = np.full(n, ROLE_THREAT)
    launch = np.zeros(n, dtype=np.int64)
    if spec.plan == "staggered":
        launch = rng.integers(spec.stagger_ticks[0], spec.stagger_ticks[1] + 1, size=n)

    gcs_bearing = rng.uniform(-math.pi, math.pi, size=spec.n_gcs)
    gcs_dist = rng.uniform(*spec.gcs_distance_m, size=spec.n_gcs)
    if spec.plan == "decoy":
        d = spec.decoy
        role[: d.count] = ROLE_DECOY
        threat_bearing = bearing[d.count :].copy()
        decoy_bearing = threat_bearing.mean() + math.pi + rng.uniform(-0.35, 0.35, size=d.count)
        bearing[: d.count] = decoy_bearing
        dist[: d.count] = d.distance_m
        dist[d.count :] = d.threat_distance_m
        speed[: d.count] = d.speed_m_s
        payload[: d.count] = d.payload
        payload[d.count :] = d.threat_payload
        controlled[: d.count] = True  # a decoy needs its pilot to evade
        gcs_bearing[:] = decoy_bearing.mean()
        gcs_dist[:] = 1000.0
    pos = p_ra + dist[:, None] * _unit(bearing)
    sites = p_ra + gcs_dist[:, None] * _unit(gcs_bearing)
    # each controlled enemy is flown by its nearest GCS; out of every GCS's range it is pre-programmed
    d_site = norm2d(pos[:, None, :] - sites[None, :, :])
    nearest = np.argmin(d_site, axis=1)
    controlled &= d_site[np.arange(n), nearest] <= params.r_egcs_m
    gcs_pos = np.where(controlled[:, None], sites[nearest], np.nan)
    return EnemyState(
        pos_m=pos,
        payload=payload.astype(np.int64),
        gcs_controlled=controlled,
        gcs_pos_m=gcs_pos,
        functional=np.ones(n, dtype=bool),
        speed_m_s=speed,
        launch_tick=launch,
        role=role,
        spoof_immune=immune,
        vel_m_s=np.zeros((n, 2)),
        gcs_sites_m=sites,
    )


def enemy_velocity(
    enemies: EnemyState,
    tick: int,
    ally_pos_m: np.ndarray,
    ally_functional: np.ndarray,
    spec: EnemySpec,
    params: WorldParams,
) -> np.ndarray:
    """The attacker's command for every enemy this tick (m/s, zero for the grounded or dead)."""
    p_ra = np.asarray(params.p_ra_m, dtype=float)
    to_ra = p_ra - enemies.pos_m
    dist = norm2d(to_ra)
    step = np.minimum(enemies.speed_m_s, dist / params.dt_s)
    vel = to_ra / np.maximum(dist, 1e-9)[:, None] * step[:, None]
    decoy = enemies.role == ROLE_DECOY
    if decoy.any():
        d = spec.decoy
        idx = np.flatnonzero(decoy)
        p = enemies.pos_m[idx]
        out = -to_ra[idx] / np.maximum(dist[idx], 1e-9)[:, None]
        goal = p_ra + out * d.standoff_m
        to_goal = goal - p
        gd = norm2d(to_goal)
        v = to_goal / np.maximum(gd, 1e-9)[:, None] * np.minimum(enemies.speed_m_s[idx], gd / params.dt_s)[:, None]
        if ally_functional.any():
            rel = p[:, None, :] - ally_pos_m[ally_functional][None, :, :]
            rd = norm2d(rel)
            j = np.argmin(rd, axis=1)
            near = rd[np.arange(idx.size), j]
            flee = near < d.evade_range_m
            away = rel[np.arange(idx.size), j] / np.maximum(near, 1e-9)[:, None]
            v[flee] = away[flee] * enemies.speed_m_s[idx][flee, None]
        vel[idx] = v
    active = enemies.functional & (enemies.launch_tick <= tick)
    vel[~active] = 0.0
    return vel
