"""The in-process link: the GCS-side stack drives a ``World`` by direct calls (``--link inproc``).

It gives exactly what the MAVLink link gives for the same seed: commands, telemetry, detections
and the red link's enemy commands go through the same rounding functions of the codec as on the
wire (``sim_vehicles.protocol.codec``), so the trajectories are bit-identical; only the sockets are gone.
The equivalence test in ``tests/gcs/test_link_equivalence.py`` checks it.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from sim_vehicles.errors import LinkError
from sim_vehicles.protocol import codec
from sim_vehicles.scenario import Scenario, load_scenario
from sim_vehicles.ticks import GR_CODE, SLOT_BITS, SLOT_CODES, STATUS_BITS, TickData, TrialStatus, assemble_tick
from sim_vehicles.vehicles import wire_args
from sim_vehicles.world import AllyActions, World


class InprocLink:
    """A ``Link`` that owns a ``World`` in this process: lockstep, no sockets, every ally always heard."""

    realtime = False
    swarm = None  # nothing announces the trial: the world is here

    def __init__(self, scenario: Scenario | str) -> None:
        self.scenario = load_scenario(scenario) if isinstance(scenario, str) else scenario
        self.world: World | None = None
        self._status: TrialStatus | None = None

    @property
    def status(self) -> TrialStatus | None:
        return self._status

    def _data(self, reward: float, ally_rewards: np.ndarray) -> TickData:
        """``tick_data_from_wire(world_wire(...))``: what the MAVLink link's GCS builds from the
        same tick, with the world's values to the wire's and back in one compiled pass
        (``kernels.inproc_view``; tests/gcs/test_protocol_kernels.py holds it to the two)."""
        w = self.world
        assert w is not None
        pos, vel, heading, eo, state, spos, lens, codes, fpos, payload, owner, ally, slot = (
            codec.framing_kernels().inproc_view(
                wire_args(w),
                w.detections.sensor_active[: w.n_gr],
                codec.ViewCodes(STATUS_BITS, SLOT_BITS, SLOT_CODES, GR_CODE),
            )
        )
        dt = w.params.dt_s
        data = assemble_tick(
            w.tick,
            w.tick * dt,
            w.n_gr,
            pos,
            vel,
            heading,
            eo,
            state,
            spos,
            lens,
            codes,
            fpos,
            payload,
            owner,
            ally,
            slot,
            np.asarray(ally_rewards, dtype=np.float64).astype(float),
            w.outcome,
            float(reward),
            int((~w.enemies.functional).sum()),
            int((~w.allies.functional).sum()),
        )
        self._status = data.status
        return data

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

    def send(self, commands: AllyActions) -> int:
        raise LinkError("InprocLink.send: the in-process link is lockstep (step sends and advances)")

    def wait_tick(self, after: int, timeout_s: float | None = None) -> TickData:
        raise LinkError("InprocLink.wait_tick: the in-process link is lockstep (no tick comes by itself)")

    def adopt(self, timeout_s: float | None = None) -> TickData:
        raise LinkError("InprocLink.adopt: no other trial on an in-process link")

    def pump(self, timeout_s: float = 0.0) -> int:
        """Nothing to service: waits ``timeout_s``."""
        if timeout_s > 0:
            time.sleep(timeout_s)
        return 0

    def heartbeat_states(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        return np.ones(n, dtype=bool), np.zeros(n)

    def tap(self, wrap: Callable[[Any], Any]) -> list:
        return []  # no sockets

    def close(self) -> None:
        self.world = None
        self._status = None
