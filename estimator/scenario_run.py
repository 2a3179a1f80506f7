"""Tracking workloads from the simulated world: a ``World`` stepped, its detections as ``Scan`` lists.

Used by the metrics tests, the quality figures and ``estimator.bench``. The truth columns of the
detections travel alongside (``TickData.truth_kind``/``truth_index``) for scoring only; the
tracker never sees them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim_vehicles.scans import Scan, ScanList
from sim_vehicles.scenario import Scenario, load_scenario
from sim_vehicles.sensors import SENSOR_KINDS, Detections
from sim_vehicles.world import AllyActions, World


def scans_from_detections(det: Detections) -> ScanList:
    """The active sensors' scans of one tick at full precision, without the truth columns (what
    the in-process link gives the GCS)."""
    bounds = det.scan_bounds()
    active = np.flatnonzero(det.sensor_active)
    return ScanList.from_spans(
        det.t_s,
        [det.sensors.ids[s] for s in active],
        [SENSOR_KINDS[k] for k in det.sensors.kind[active]],
        det.sensor_pos_m[active],
        bounds[active],
        bounds[active + 1],
        det.det_pos_m,
        det.det_payload,
    )


@dataclass
class TickData:
    """One tick of a recorded workload: what the tracker gets, and the truth to score it."""

    t_s: float
    scans: list[Scan]
    ally_pos_m: np.ndarray  # (N, 2) functional allies (their telemetry)
    enemy_pos_m: np.ndarray  # (E', 2) flying functional enemies
    enemy_index: np.ndarray  # (E',) their indices
    enemy_payload: np.ndarray  # (E',)
    enemy_gcs: np.ndarray  # (E',) bool
    det_pos_m: np.ndarray  # (K, 2) every detection of the tick
    det_truth_kind: np.ndarray  # (K,)
    det_truth_index: np.ndarray  # (K,)


def pursuit_actions(world: World, chase_fraction: float, fire: bool = False) -> AllyActions:
    """Hover, except a fraction of the allies fly at the nearest enemy (truth; only to move the
    sensors); with ``fire`` they spoof it when in range (so that tracks of neutralized drones must go)."""
    act = AllyActions.hold(world.n_allies, world.n_gr)
    n_chase = int(round(chase_fraction * world.n_allies))
    if n_chase == 0:
        return act
    e = world.enemies
    live = e.functional & (e.launch_tick <= world.tick)
    if not live.any():
        return act
    ep = e.pos_m[live]
    ap = world.allies.pos_m[:n_chase]
    d = np.linalg.norm(ap[:, None] - ep[None], axis=2)
    tgt = ep[d.argmin(axis=1)] - ap
    act.speed_ratio[:n_chase] = 1.0
    act.move_angle_rad[:n_chase] = np.arctan2(tgt[:, 1], tgt[:, 0])
    if fire:
        act.spoof[:n_chase] = d.min(axis=1) <= world.params.r_n_m
    act.heading_rate[:n_chase] = np.clip(
        (np.arctan2(tgt[:, 1], tgt[:, 0]) - world.allies.heading_rad[:n_chase] + math.pi) % (2 * math.pi) - math.pi,
        -1,
        1,
    )
    return act


def record(
    scenario: str | Scenario = "overloaded",
    seed: int = 0,
    ticks: int = 300,
    chase_fraction: float = 0.0,
    fire: bool = False,
) -> list[TickData]:
    """Run a world for up to ``ticks`` ticks (stops at the end of the trial) and keep every tick."""
    w = World(load_scenario(scenario) if isinstance(scenario, str) else scenario, seed=seed)
    out = []
    for _ in range(ticks):
        det = w.detections
        e = w.enemies
        live = e.functional & (e.launch_tick <= w.tick)
        out.append(
            TickData(
                t_s=w.t_s,
                scans=scans_from_detections(det),
                ally_pos_m=w.allies.pos_m[w.allies.functional].copy(),
                enemy_pos_m=e.pos_m[live].copy(),
                enemy_index=np.flatnonzero(live),
                enemy_payload=e.payload[live].copy(),
                enemy_gcs=e.gcs_controlled[live].copy(),
                det_pos_m=det.det_pos_m.copy(),
                det_truth_kind=det.truth_kind.copy(),
                det_truth_index=det.truth_index.copy(),
            )
        )
        if not w.alive:
            break
        w.step(pursuit_actions(w, chase_fraction, fire))
    return out
