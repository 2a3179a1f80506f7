"""The in-process link: the GCS-side stack drives a ``World`` by direct calls (``--link inproc``).

It gives exactly what the MAVLink link gives for the same seed: the same telemetry, scans and
trial status (the equivalence test in ``tests/gcs`` checks it), only without sockets.
"""

from __future__ import annotations

import numpy as np

from estimator.types import Scan
from gcs.link.base import AlliesView, TickData, TrialStatus
from sim_vehicles.scenario import Scenario, load_scenario
from sim_vehicles.sensors import SENSOR_KINDS, Detections
from sim_vehicles.world import AllyActions, World


def scans_from_detections(det: Detections) -> list[Scan]:
    """The active sensors' scans of one tick, without the truth columns."""
    bounds = det.scan_bounds()
    out = []
    for s in np.flatnonzero(det.sensor_active):
        lo, hi = bounds[s], bounds[s + 1]
        out.append(
            Scan(
                t_s=det.t_s,
                sensor_id=det.sensors.ids[s],
                sensor_kind=SENSOR_KINDS[det.sensors.kind[s]],
                sensor_pos_m=det.sensor_pos_m[s].copy(),
                pos_m=det.det_pos_m[lo:hi].copy(),
                payload=det.det_payload[lo:hi].copy(),
            )
        )
    return out


def allies_view(world: World) -> AlliesView:
    a = world.allies
    n = world.n_allies
    return AlliesView(
        sysid=np.arange(1, n + 1),
        pos_m=a.pos_m.copy(),
        vel_m_s=a.vel_m_s.copy(),
        heading_rad=a.heading_rad.copy(),
        eo_rad=a.eo_rad.copy(),
        functional=a.functional.copy(),
        radar_on=a.radar_on.copy(),
        emp_used=a.emp_used.copy(),
        link_up=np.ones(n, dtype=bool),
        since_heartbeat_s=np.zeros(n),
    )


class InprocLink:
    """A ``Link`` that owns a ``World`` in this process."""

    def __init__(self, scenario: Scenario | str) -> None:
        self.scenario = load_scenario(scenario) if isinstance(scenario, str) else scenario
        self.world: World | None = None

    def _data(self, reward: float, ally_rewards: np.ndarray) -> TickData:
        w = self.world
        assert w is not None
        status = TrialStatus(
            tick=w.tick,
            outcome=w.outcome,
            team_reward=float(reward),
            ally_rewards=np.asarray(ally_rewards, dtype=float),
            neutralized=int((~w.enemies.functional).sum()),
            allies_lost=int((~w.allies.functional).sum()),
        )
        return TickData(t_s=w.t_s, allies=allies_view(w), scans=scans_from_detections(w.detections), status=status)

    def reset(self, seed: int | None) -> TickData:
        self.world = World(self.scenario, seed=seed)
        return self._data(0.0, np.zeros(self.world.n_allies))

    def step(self, commands: AllyActions) -> TickData:
        if self.world is None:
            raise RuntimeError("InprocLink.step before reset")
        res = self.world.step(commands)
        return self._data(res.reward, res.ally_rewards)

    def close(self) -> None:
        self.world = None
