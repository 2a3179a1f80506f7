"""An operator script (``policies/scripts/*.cuas``) applied in-process to the supervision layer.

The live ground station applies console commands to its ``Supervisor``; until that application
exists, the experiments drive the very same script machinery (``policies.script_source.ScriptSource``,
``resolve_track``) and the policies' ``Supervisor`` from here, tick by tick, in-process:

- ``assign D TRACK``: the drone pursues that track (the designation is kept and resolved again
  while it yields nothing or its track is gone); the drone layer flies it, so any motion order
  of the operator on that drone is dropped;
- ``takeover D``: the drone holds where it is; ``goto D X Y``: it flies there at top speed and
  holds; ``vel D SR DEG``: it flies that way (all three are operator motion orders);
- ``unassign D``: the tactics layer picks the target again; ``release D``: everything back.

Other commands (status, tracks, fire, reward, ...) have no effect here. The loops are over the
handful of drones an operator names, not over the swarm.
"""

from __future__ import annotations

import math

import numpy as np

from policies import orders as O
from policies.designations import TrackRef, resolve_track
from policies.script_source import ScriptSource
from policies.supervision import Supervisor
from policies.tracks import TrackArrays
from policies.watch_operator import WATCH_OPERATOR, WatchOperator
from sim_vehicles.params import WorldParams


class ScriptOperator:
    """Feeds a ``ScriptSource`` into a ``Supervisor`` every tick (call ``apply`` before ``act``)."""

    def __init__(self, script: str, params: WorldParams) -> None:
        self.script_name = script
        self.params = params
        self.reset()

    def reset(self) -> None:
        self.source = ScriptSource.load(self.script_name)
        self.designation: dict[int, TrackRef] = {}
        self.assigned: dict[int, int] = {}
        self.goto: dict[int, tuple[float, float]] = {}
        self.hold: set[int] = set()
        self.vel: dict[int, tuple[float, float]] = {}
        self.commands = 0

    def _drop_motion(self, d: int, sup: Supervisor) -> None:
        self.goto.pop(d, None)
        self.vel.pop(d, None)
        self.hold.discard(d)
        sup.release(d, "motion")

    def apply(self, tick: int, t_s: float, allies_pos_m: np.ndarray, tracks: TrackArrays, sup: Supervisor) -> None:
        n = allies_pos_m.shape[0]
        if sup.orders.target_id.shape[0] != n:
            sup.resize(n)
        for cmd in self.source.poll(tick, t_s):
            d = cmd.index
            if d is None or d >= n:
                continue
            self.commands += 1
            if isinstance(cmd, O.Assign):
                self.designation[d] = cmd.target
                self.assigned.pop(d, None)
                self._drop_motion(d, sup)
            elif isinstance(cmd, O.Unassign):
                self.designation.pop(d, None)
                self.assigned.pop(d, None)
                sup.release(d, "assignment")
            elif isinstance(cmd, O.Takeover):
                self._drop_motion(d, sup)
                self.hold.add(d)
            elif isinstance(cmd, O.Goto):
                self._drop_motion(d, sup)
                self.goto[d] = (cmd.x_m, cmd.y_m)
            elif isinstance(cmd, O.Vel):
                self._drop_motion(d, sup)
                self.vel[d] = (cmd.speed_ratio, cmd.angle_rad)
            elif isinstance(cmd, O.Release):
                self.designation.pop(d, None)
                self.assigned.pop(d, None)
                self._drop_motion(d, sup)
                sup.release(d, "all")
        # designations: keep them pointed at a live track
        for d, ref in self.designation.items():
            tid = self.assigned.get(d)
            if tid is None or not (tracks.ids == tid).any():
                tid = resolve_track(ref, tracks.ids, tracks.pos_m, center_m=self.params.p_ra_m)
                if tid is None:
                    self.assigned.pop(d, None)
                    sup.release(d, "assignment")
                    continue
                self.assigned[d] = tid
            sup.assign(d, tid)
        # motion orders
        step_m = self.params.v_sr_max_m_s * self.params.dt_s
        for d in self.hold:
            sup.move(d, 0.0, 0.0)
        for d, (x, y) in self.goto.items():
            dx, dy = x - allies_pos_m[d, 0], y - allies_pos_m[d, 1]
            dist = math.hypot(dx, dy)
            sup.move(d, min(1.0, dist / step_m), math.atan2(dy, dx))
        for d, (sr, ang) in self.vel.items():
            sup.move(d, sr, ang)


def make_operator(name: str, params: WorldParams):
    """The operator called ``name``: the track-watching pseudo-human (``watch-operator``,
    ``policies.watch_operator``) or a shipped or given operator script."""
    return WatchOperator(params) if name == WATCH_OPERATOR else ScriptOperator(name, params)
