"""What the GCS-side stack receives each tick, and the interface every link implements.

The GCS never sees enemy truth: ``TickData`` carries the allies' own telemetry, the sensors'
scans (positions without identities) and the trial status (outcome, rewards) of the simulation
clock. Commands are ``AllyActions`` rows indexed like ``AlliesView`` (sysid = index + 1).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from estimator.types import Scan
from sim_vehicles.scenario import Scenario
from sim_vehicles.world import AllyActions


@dataclass
class AlliesView:
    """The allies as their telemetry reports them (index i is the vehicle with sysid i + 1)."""

    sysid: np.ndarray  # (N,) int
    pos_m: np.ndarray  # (N, 2) local frame, x east, y north
    vel_m_s: np.ndarray  # (N, 2)
    heading_rad: np.ndarray  # (N,)
    eo_rad: np.ndarray  # (N,) EO angle relative to the heading
    functional: np.ndarray  # (N,) bool
    radar_on: np.ndarray  # (N,) bool
    emp_used: np.ndarray  # (N,) bool
    link_up: np.ndarray  # (N,) bool: heartbeats arriving
    since_heartbeat_s: np.ndarray  # (N,) time since the last heartbeat

    def __len__(self) -> int:
        return int(self.sysid.shape[0])


@dataclass
class TrialStatus:
    """The simulation clock's report for the tick that just ran."""

    tick: int  # the tick now reached (the world's t)
    outcome: str | None  # success | defeat | timeout | None while running
    team_reward: float  # r(x_t, u_t) of the step that led here
    ally_rewards: np.ndarray  # (N,) the same, per ally
    neutralized: int  # enemies neutralized so far (effectors and lost links)
    allies_lost: int  # allies no longer functional

    @property
    def done(self) -> bool:
        return self.outcome is not None


@dataclass
class TickData:
    """Everything the GCS learns at one tick."""

    t_s: float
    allies: AlliesView
    scans: list[Scan]
    status: TrialStatus


class Link(Protocol):
    """A lockstep link to one world: reset it, then step it one tick per command set."""

    scenario: Scenario

    def reset(self, seed: int | None) -> TickData:
        """Start a new trial of the link's scenario with ``seed``; returns tick 1's data."""
        ...

    def step(self, commands: AllyActions) -> TickData:
        """Send the commands for this tick, advance the world one tick, return the new data."""
        ...

    def close(self) -> None:
        ...
