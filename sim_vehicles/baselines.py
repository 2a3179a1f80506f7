"""Two reference policies on truth, to give the scenarios a difficulty scale (README).

- ``RandomPolicy``: uniform random speed ratio and moving angle, effectors always on.
- ``PursuitPolicy``: every ally flies straight at its closest living enemy (pure pursuit, no lead)
  at full speed, slowing to land on it, and fires GPS spoofing (and jamming) within r_N.

They read the world's truth: they are yardsticks for the world, not ground-station policies
(those live in ``policies/`` and see only tracks).
"""

from __future__ import annotations

import numpy as np

from sim_vehicles.geometry import norm2d
from sim_vehicles.world import AllyActions, World


class RandomPolicy:
    def __init__(self, seed: int | None = None) -> None:
        self.rng = np.random.default_rng(seed)

    def __call__(self, world: World) -> AllyActions:
        n = world.n_allies
        act = AllyActions.hold(n, world.n_gr)
        act.speed_ratio = self.rng.random(n)
        act.move_angle_rad = self.rng.uniform(-np.pi, np.pi, n)
        act.spoof[:] = True
        act.jam[:] = True
        return act


class PursuitPolicy:
    """Pure pursuit of the closest living enemy, effectors fired by rule within r_N."""

    def __call__(self, world: World) -> AllyActions:
        a, e, p = world.allies, world.enemies, world.params
        act = AllyActions.hold(world.n_allies, world.n_gr)
        alive = np.flatnonzero(e.functional)
        if alive.size == 0:
            return act
        rel = e.pos_m[alive][None, :, :] - a.pos_m[:, None, :]
        dist = norm2d(rel)
        j = np.argmin(dist, axis=1)
        rows = np.arange(world.n_allies)
        d = dist[rows, j]
        v = rel[rows, j]
        act.move_angle_rad = np.arctan2(v[:, 1], v[:, 0])
        act.speed_ratio = np.minimum(1.0, d / (p.v_sr_max_m_s * p.dt_s))
        act.heading_rate = np.clip((act.move_angle_rad - a.heading_rad + np.pi) % (2 * np.pi) - np.pi, -1, 1)
        near = d <= p.r_n_m
        act.spoof = near.copy()
        act.jam = near.copy()
        return act
