"""``cuas bench world``: world ticks per second, in-process, all sensors on, one core.

Only ``World.step`` is timed (the pursuit policy that drives it is not). Workloads: 5 allies vs 3 enemies (the ``default`` scenario with its counts pinned) and 50 vs 100
(``overloaded``). Allies pursue the closest enemy (truth), so that effectors, deaths and resets
happen as in a real run; a trial that ends is reset with the next seed and the clock keeps going.
"""

from __future__ import annotations

import dataclasses
import time

from sim_vehicles.baselines import PursuitPolicy
from sim_vehicles.scenario import Scenario, load_scenario
from sim_vehicles.world import World


def pinned(name: str, n_allies: int, n_enemies: int) -> Scenario:
    sc = load_scenario(name)
    return dataclasses.replace(
        sc,
        allies=dataclasses.replace(sc.allies, count=(n_allies, n_allies)),
        enemies=dataclasses.replace(sc.enemies, count=(n_enemies, n_enemies)),
    )


def ticks_per_s(scenario: Scenario, ticks: int, seed: int = 0) -> tuple[float, float]:
    """(ticks per second, mean detections per tick) over ``ticks`` ticks."""
    world = World(scenario, seed=seed)
    policy = PursuitPolicy()
    dets = 0
    # warm-up
    for _ in range(20):
        world.step(policy(world))
    world.reset(seed)
    elapsed = 0.0
    clock = time.perf_counter
    for _ in range(ticks):
        if not world.alive:
            seed += 1
            world.reset(seed)
        action = policy(world)
        start = clock()
        world.step(action)  # dynamics, reward, termination and every sensor
        elapsed += clock() - start
        dets += len(world.detections)
    return ticks / elapsed, dets / ticks


def run(quick: bool = False) -> dict[str, float]:
    n_small, n_big = (1000, 100) if quick else (20000, 2000)
    small, dets_small = ticks_per_s(pinned("default", 5, 3), n_small)
    big, dets_big = ticks_per_s(pinned("overloaded", 50, 100), n_big)
    return {
        "world_ticks_per_s_5v3": round(small, 1),
        "world_ticks_per_s_50v100": round(big, 1),
        "detections_per_tick_5v3": round(dets_small, 2),
        "detections_per_tick_50v100": round(dets_big, 2),
    }
