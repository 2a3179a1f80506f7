"""The enemy's side: initial enemy configuration and the scripted attacker (the enemy GCS).

Enemies fly straight to the restricted area at their own speed, or, when the scenario makes them
manoeuvre (``weave_rad``), with their heading weaving about that course: an offset ``weave_rad
sin(2 pi t / period + phase_j)`` (enemy j's phase ``j`` times the golden angle), faded out within
``WEAVE_FADE_M`` of the area so that they still arrive. The attack plan decides when they launch
(``direct``: all at once; ``staggered``: random launch delays) and, in the ``decoy`` plan, gives
a few enemies the decoy role: they fly to a stand-off distance from the area, loiter there, and
flee straight away from any ally that comes within ``evade_range_m``. ``decoy-family`` draws a
decoy attack anew every trial (``spawn_decoy_family``: how many decoys and threats, the decoys'
side, spread and loiter radius, the threats' bearings, speeds, launch delays and payloads).
``attacker`` is the command (a kernel: ``sim_vehicles.kernels`` holds its compiled form).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from sim_vehicles.compiled import kernel
from sim_vehicles.geometry import norm2d
from sim_vehicles.params import WorldParams
from sim_vehicles.scenario import EnemySpec
from sim_vehicles.state import Allies, Enemies

ROLE_THREAT, ROLE_DECOY = 0, 1
WEAVE_FADE_M = 200.0  # a weave's amplitude shrinks linearly to 0 within this distance of the area
GOLDEN_RAD = math.pi * (3.0 - math.sqrt(5.0))  # enemy j's weave phase is j times this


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
    standoff_m: float | None = None  # the decoys' loiter radius of this trial (None: the spec's)
    evade_range_m: float | None = None  # they flee an ally this close (None: the spec's)


def _unit(angle: np.ndarray) -> np.ndarray:
    return np.stack((np.cos(angle), np.sin(angle)), axis=-1)


def spawn_enemies(rng: np.random.Generator, spec: EnemySpec, params: WorldParams) -> EnemyState:
    """Draw the enemies of one trial from the scenario's distributions."""
    if spec.plan == "decoy-family":
        return spawn_decoy_family(rng, spec, params)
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


def spawn_decoy_family(rng: np.random.Generator, spec: EnemySpec, params: WorldParams) -> EnemyState:
    """One decoy attack of the family ``spec.family`` (``DecoyFamily``): decoys first, then threats.
    The decoys' side is uniform around the area; one enemy GCS, 1000 m out on that side, flies them."""
    f = spec.family
    p_ra = np.asarray(params.p_ra_m, dtype=float)
    n_d = int(rng.integers(f.decoys[0], f.decoys[1] + 1))
    n_t = int(rng.integers(f.threats[0], f.threats[1] + 1))
    n = n_d + n_t
    side = rng.uniform(-math.pi, math.pi)
    spread = rng.uniform(*f.decoy_spread_rad)
    standoff = float(rng.uniform(*f.standoff_m))
    evade = float(rng.uniform(*f.evade_range_m))
    bearing = np.concatenate(
        (side + spread * rng.uniform(-0.5, 0.5, size=n_d), side + math.pi + rng.uniform(*f.threat_offset_rad, size=n_t))
    )
    dist = np.concatenate(
        (standoff + rng.uniform(*f.decoy_gap_m, size=n_d), rng.uniform(*f.threat_distance_m, size=n_t))
    )
    speed = np.concatenate((rng.uniform(*f.decoy_speed_m_s, size=n_d), rng.uniform(*f.threat_speed_m_s, size=n_t)))
    payload = np.concatenate(
        (
            rng.integers(f.decoy_payload[0], f.decoy_payload[1] + 1, size=n_d),
            rng.integers(f.threat_payload[0], f.threat_payload[1] + 1, size=n_t),
        )
    )
    launch = np.concatenate(
        (
            np.zeros(n_d, dtype=np.int64),
            np.rint(rng.uniform(*f.threat_delay_s, size=n_t) / params.dt_s).astype(np.int64),
        )
    )
    role = np.concatenate((np.full(n_d, ROLE_DECOY), np.full(n_t, ROLE_THREAT)))
    controlled = np.concatenate((np.ones(n_d, dtype=bool), rng.random(n_t) < spec.gcs_controlled_prob))
    immune = rng.random(n) < spec.spoof_immune_prob
    site = p_ra + 1000.0 * _unit(np.array([side]))
    pos = p_ra + dist[:, None] * _unit(bearing)
    controlled &= norm2d(pos - site) <= params.r_egcs_m
    gcs_pos = np.where(controlled[:, None], site, np.nan)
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
        gcs_sites_m=site,
        standoff_m=standoff,
        evade_range_m=evade,
    )


class AttackPlan(NamedTuple):
    """What the scripted attacker's command reads of the scenario (constant during a trial)."""

    p_ra_m: np.ndarray  # (2,) p_RA, the area every threat flies at
    dt_s: float
    standoff_m: float  # a decoy's stand-off distance from the area
    evade_range_m: float  # a decoy flees an ally that comes this close
    weave_rad: float  # amplitude of the threats' heading weave (0: straight)
    weave_period_ticks: float  # its period

    @classmethod
    def of(cls, spec: EnemySpec, params: WorldParams, enemies: EnemyState | None = None) -> AttackPlan:
        """The plan of a trial: ``enemies``' own decoy knobs when it has them, else the spec's."""
        standoff = enemies.standoff_m if enemies is not None and enemies.standoff_m is not None else None
        evade = enemies.evade_range_m if enemies is not None and enemies.evade_range_m is not None else None
        return cls(
            p_ra_m=np.asarray(params.p_ra_m, dtype=float),
            dt_s=float(params.dt_s),
            standoff_m=float(spec.decoy.standoff_m if standoff is None else standoff),
            evade_range_m=float(spec.decoy.evade_range_m if evade is None else evade),
            weave_rad=float(spec.weave_rad),
            weave_period_ticks=float(spec.weave_period_s / params.dt_s),
        )


@kernel("sim_vehicles.kernels:attacker")
def attacker(enemies: Enemies, allies: Allies, tick: int, plan: AttackPlan) -> np.ndarray:
    """The scripted attacker's command for every enemy at tick ``tick`` (E, 2) m/s: straight to the
    restricted area at most at the enemy's speed (without overshooting it), turned by the weave's
    offset when the threats manoeuvre; a decoy to its
    stand-off point on its side of the area, or, when the nearest functional ally (the first one
    of equals) is within ``evade_range_m``, straight away from it at full speed; zero for the
    grounded and the dead."""
    to_ra = plan.p_ra_m - enemies.pos_m
    dist = norm2d(to_ra)
    step = np.minimum(enemies.speed_m_s, dist / plan.dt_s)
    vel = to_ra / np.maximum(dist, 1e-9)[:, None] * step[:, None]
    if plan.weave_rad > 0.0:
        j = np.arange(vel.shape[0])
        off = plan.weave_rad * np.minimum(1.0, dist / WEAVE_FADE_M)
        off = off * np.sin(2.0 * math.pi * tick / plan.weave_period_ticks + j * GOLDEN_RAD)
        c, s = np.cos(off), np.sin(off)
        vel = np.stack((c * vel[:, 0] - s * vel[:, 1], s * vel[:, 0] + c * vel[:, 1]), axis=1)
    decoy = enemies.role == ROLE_DECOY
    if decoy.any():
        idx = np.flatnonzero(decoy)
        p = enemies.pos_m[idx]
        out = -to_ra[idx] / np.maximum(dist[idx], 1e-9)[:, None]
        goal = plan.p_ra_m + out * plan.standoff_m
        to_goal = goal - p
        gd = norm2d(to_goal)
        v = to_goal / np.maximum(gd, 1e-9)[:, None] * np.minimum(enemies.speed_m_s[idx], gd / plan.dt_s)[:, None]
        if allies.functional.any():
            rel = p[:, None, :] - allies.pos_m[allies.functional][None, :, :]
            rd = norm2d(rel)
            j = np.argmin(rd, axis=1)
            near = rd[np.arange(idx.size), j]
            flee = near < plan.evade_range_m
            away = rel[np.arange(idx.size), j] / np.maximum(near, 1e-9)[:, None]
            v[flee] = away[flee] * enemies.speed_m_s[idx][flee, None]
        vel[idx] = v
    vel[~(enemies.functional & (enemies.launch_tick <= tick))] = 0.0
    return vel
