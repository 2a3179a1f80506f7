"""Small hand-built worlds for the equation tests."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from sim_vehicles.attacker import EnemyState
from sim_vehicles.scenario import load_scenario
from sim_vehicles.world import AllyActions, AllyState, World


def build_world(
    ally_pos,
    enemy_pos,
    *,
    payload=None,
    controlled=None,
    gcs_pos=None,
    speed=0.0,
    params=None,
    seed=0,
    heading=None,
    gr_heading=0.0,
) -> World:
    """A world whose allies and enemies stand exactly where the test puts them."""
    sc = load_scenario("default")
    if params is not None:
        sc = dataclasses.replace(sc, params=dataclasses.replace(sc.params, **params))
    ally_pos = np.asarray(ally_pos, dtype=float).reshape(-1, 2)
    enemy_pos = np.asarray(enemy_pos, dtype=float).reshape(-1, 2)
    n, ne = len(ally_pos), len(enemy_pos)
    sc = dataclasses.replace(
        sc,
        allies=dataclasses.replace(sc.allies, count=(n, n)),
        enemies=dataclasses.replace(sc.enemies, count=(max(ne, 1), max(ne, 1))),
    )
    w = World(sc, seed=seed)
    gc = np.asarray(sc.params.p_gc_m, dtype=float)
    allies = AllyState(
        pos_m=ally_pos.copy(),
        heading_rad=np.zeros(n) if heading is None else np.asarray(heading, dtype=float),
        eo_rad=np.zeros(n),
        functional=np.ones(n, dtype=bool),
        gcs_controlled=np.ones(n, dtype=bool),
        gcs_pos_m=np.repeat(gc[None], n, axis=0),
        radar_on=np.ones(n, dtype=bool),
        emp_used=np.zeros(n, dtype=bool),
        home_m=ally_pos.copy(),
        vel_m_s=np.zeros((n, 2)),
    )
    controlled = np.zeros(ne, dtype=bool) if controlled is None else np.asarray(controlled, dtype=bool)
    if gcs_pos is None:
        gcs_pos = np.where(controlled[:, None], enemy_pos, np.nan)
    enemies = EnemyState(
        pos_m=enemy_pos.copy(),
        payload=np.full(ne, 3) if payload is None else np.asarray(payload),
        gcs_controlled=controlled,
        gcs_pos_m=np.asarray(gcs_pos, dtype=float).reshape(ne, 2),
        functional=np.ones(ne, dtype=bool),
        speed_m_s=np.full(ne, float(speed)),
        launch_tick=np.zeros(ne, dtype=np.int64),
        role=np.zeros(ne, dtype=np.int64),
        spoof_immune=np.zeros(ne, dtype=bool),
        vel_m_s=np.zeros((ne, 2)),
        gcs_sites_m=np.zeros((1, 2)),
    )
    w.set_state(allies=allies, enemies=enemies, gr_heading_rad=np.full(len(sc.params.p_gr_m), gr_heading))
    return w


def still(world: World) -> AllyActions:
    act = AllyActions.hold(world.n_allies, world.n_gr)
    act.gr_rate[:] = 0.0
    return act


@pytest.fixture
def make_world():
    return build_world
