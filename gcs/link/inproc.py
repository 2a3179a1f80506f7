"""The in-process link: the GCS-side stack drives a ``World`` by direct calls (``--link inproc``).

It gives exactly what the MAVLink link gives for the same seed: commands, telemetry, detections
and the red link's enemy commands go through the same rounding functions of the codec as on the
wire (``gcs.protocol.codec``), so the trajectories are bit-identical; only the sockets are gone.
The equivalence test in ``tests/gcs/test_link_equivalence.py`` checks it.
"""

from __future__ import annotations

import numpy as np

from gcs.link.base import TickData, tick_data_from_wire
from gcs.protocol import codec
from sim_vehicles.scenario import Scenario, load_scenario
from sim_vehicles.vehicles import world_wire
from sim_vehicles.world import AllyActions, World


class InprocLink:
    """A ``Link`` that owns a ``World`` in this process."""

    def __init__(self, scenario: Scenario | str) -> None:
        self.scenario = load_scenario(scenario) if isinstance(scenario, str) else scenario
        self.world: World | None = None

    def _data(self, reward: float, ally_rewards: np.ndarray) -> TickData:
        w = self.world
        assert w is not None
        allies, gr_pos, gr_active, det = world_wire(w, ally_rewards)
        return tick_data_from_wire(
            w.tick, w.params.dt_s, allies, gr_pos, gr_active, det, w.outcome, float(reward),
            int((~w.enemies.functional).sum()), int((~w.allies.functional).sum()),
        )

    def reset(self, seed: int | None) -> TickData:
        self.world = World(self.scenario, seed=seed)
        return self._data(0.0, np.zeros(self.world.n_allies))

    def step(self, commands: AllyActions) -> TickData:
        w = self.world
        if w is None:
            raise RuntimeError("InprocLink.step before reset")
        p = w.params
        acts = codec.roundtrip_actions(commands, p.v_sr_max_m_s, p.v_as_max_rad_s)
        enemy = codec.fleet_roundtrip(w.attacker_command())
        res = w.step(acts, enemy)
        return self._data(res.reward, res.ally_rewards)

    def close(self) -> None:
        self.world = None
