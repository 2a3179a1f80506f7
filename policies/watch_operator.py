"""The pseudo-human operator of the decoy family: it reads the tracks only, as a person at the
console would, and knows nothing of the trial's seed or of which enemy is a decoy.

What it watches, every ``every_ticks`` ticks: each track's distance to the restricted area over
the last ``window_s`` seconds. A track that has been closing on the area for that whole window,
faster than ``closing_m_s`` on average and still farther out than ``guard_m``, is *inbound*; the
others (loitering at a stand-off, running away, just appeared) are not. Its orders:

- each inbound track gets ``per_threat`` drones (``assign D TRACK``): the free drones nearest to it
  (a drone is free when the operator has not assigned it already);
- a drone whose assigned track is gone (destroyed, or lost by the tracker) is handed back to the
  tactics layer (``unassign``), as is a drone whose track stops being inbound after it was given
  (a track that turned away);
- every other drone stays with the tactics layer (which, with the closest-enemy rule, chases the
  loitering decoys).

It has the same ``reset`` / ``apply`` interface as ``policies.script_operator.ScriptOperator`` and
drives the same ``Supervisor``; its orders are the human advice of the tactics layer's learning
(``assign``/``unassign``). The loops are over tracks and the handful of drones it orders.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from policies.supervision import Supervisor
from policies.tracks import TrackArrays, TrendWatch
from sim_vehicles.params import WorldParams

WATCH_OPERATOR = "watch-operator"
"""Its name where an operator script's is expected (``cuas experiment``'s decoy runs, ``--operator``)."""


@dataclass(frozen=True, kw_only=True)
class WatchParams:
    every_ticks: int = 5
    """How often the operator looks at the tracks."""
    window_s: float = 15.0
    """A track is inbound when it has closed on the area over this whole window (30 s let a
    quick threat in: 34/40 held-out decoy-family trials won against 37/40 at 15 s and 36/40 at 10 s)..."""
    closing_m_s: float = 2.0
    """... at least this fast on average ..."""
    guard_m: float = 150.0
    """... and is still this far outside the area's edge."""
    per_threat: int = 2
    """Drones sent after each inbound track."""


class WatchOperator:
    """The operator described in the module's docstring (call ``apply`` before the stack's ``act``)."""

    script_name = WATCH_OPERATOR

    def __init__(self, params: WorldParams, prm: WatchParams = WatchParams()) -> None:
        self.params, self.prm = params, prm
        self.area = np.asarray(params.p_ra_m, dtype=float)
        self.reset()

    def reset(self) -> None:
        self.trend = TrendWatch(self.area, self.prm.window_s)
        self.assigned: dict[int, int] = {}  # drone -> track id it was sent after
        self.commands = 0

    def inbound(self, t_s: float, tracks: TrackArrays) -> set[int]:
        """Record the tracks' distances to the area at ``t_s``; the ids of the inbound tracks."""
        trend = self.trend.update(t_s, tracks)
        edge = self.params.r_ra_m + self.prm.guard_m
        out = set()
        for tid, rate in zip(tracks.ids.tolist(), trend.tolist(), strict=True):
            h = self.trend.history[tid]
            if t_s - h[0][0] < self.prm.window_s - 1e-9 or rate < self.prm.closing_m_s or h[-1][1] <= edge:
                continue
            # closed on the area over the whole window, not only on average: every look nearer
            if all(b[1] - a[1] <= 1.0 for a, b in zip(list(h)[:-1], list(h)[1:], strict=True)):
                out.add(tid)
        return out

    def apply(self, tick: int, t_s: float, allies_pos_m: np.ndarray, tracks: TrackArrays, sup: Supervisor) -> None:
        n = allies_pos_m.shape[0]
        if sup.orders.target_id.shape[0] != n:
            sup.resize(n)
        if tick % self.prm.every_ticks:
            return
        inbound = self.inbound(t_s, tracks)
        live = set(tracks.ids.tolist())
        for d, tid in list(self.assigned.items()):
            if tid not in live or tid not in inbound:
                del self.assigned[d]
                sup.release(d, "assignment")  # unassign: back to the tactics layer
                self.commands += 1
        if not inbound:
            return
        row = {tid: k for k, tid in enumerate(tracks.ids.tolist())}
        chasing = {tid: sum(1 for t in self.assigned.values() if t == tid) for tid in inbound}
        alive = np.isfinite(allies_pos_m).all(axis=1)
        # the most urgent first: the inbound track nearest the area
        for tid in sorted(inbound, key=lambda t: math.dist(tracks.pos_m[row[t]], self.area)):
            need = self.prm.per_threat - chasing[tid]
            if need <= 0:
                continue
            free = [i for i in range(n) if i not in self.assigned and alive[i]]
            if not free:
                break
            p = tracks.pos_m[row[tid]]
            for i in sorted(free, key=lambda i: math.dist(allies_pos_m[i], p))[:need]:
                self.assigned[i] = tid
                sup.assign(i, tid)
                self.commands += 1
