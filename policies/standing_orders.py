"""Standing orders: what the operator's commands leave standing (designations, takeover, vel, goto,
intercept, the ``reward D approach`` judgement).

``StandingOrders`` keeps them and re-evaluates them each tick on plain arrays for the supervision
layer (``policies.supervision.Supervisor``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from policies.designations import TrackRef, resolve_track
from policies.orders import Assign, Command, Goto, Intercept, Release, Reward, Takeover, Unassign, Vel
from policies.tracks import index_rows

NO_TRACK = -1
_FREE, _HOLD, _VEL, _GOTO, _INTERCEPT = 0, 1, 2, 3, 4


class StandingOrders:
    """What the operator's commands leave standing, re-evaluated every tick on plain arrays.

    ``apply`` takes the commands of ``poll``; each tick ``targets`` gives the track id each
    drone's designation resolves to (a resolved id is kept while its track lives, resolved again
    when it is gone, -1 while nothing fits) and ``motion`` the operator's speed ratio and moving
    angle where the operator flies the drone. The caller hands both to the supervision layer
    (``Supervisor.assign`` / ``move`` / ``release``). Semantics:

    - ``takeover D``: the operator flies D; it holds its position (speed 0) until told otherwise;
    - ``vel D SR ANG``: the operator flies D at that speed ratio and angle;
    - ``goto D X Y``: the operator flies D straight to (X, Y) at full speed, then holds there;
    - ``intercept D [R]``: the operator flies D straight at its target (its assignment this tick)
      at full speed, slowing on the last tick's distance, whenever that target is within R metres;
      farther out (or without a target) the drone layer flies D;
    - ``assign D TRACK``: D's target is TRACK; the flight goes back to the drone layer (it ends a
      takeover, ``vel`` or ``goto`` of D); ``unassign D`` gives the target back to the tactics;
    - ``reward D approach``: from now on, reward advice +1 for D every tick it closes on its target
      and -1 every tick it opens (``judged``; the live loop gives it);
    - ``release D``: the operator lets go of D entirely (target, flight and judgement).

    Other commands (fire, reward, pause, demo, ...) are one-shot: the live loop acts on them.
    """

    def __init__(self, n_drones: int) -> None:
        self.n = int(n_drones)
        self.designation: list[TrackRef | None] = [None] * self.n
        self.locked = np.full(self.n, NO_TRACK, dtype=np.int64)
        self.mode = np.full(self.n, _FREE, dtype=np.int8)
        self.vel = np.zeros((self.n, 2))  # (speed ratio, angle rad) for vel
        self.goal_m = np.zeros((self.n, 2))  # goto point, or the hold point
        self.range_m = np.full(self.n, np.inf)  # intercept: the target's distance that engages it
        self.judged = np.zeros(self.n, dtype=bool)  # reward D approach
        self.engaged = np.zeros(self.n, dtype=bool)  # intercept: this tick the operator flies D at its target

    def apply(self, cmd: Command, ally_pos_m: np.ndarray) -> bool:
        """Record a standing command; False for a one-shot command (nothing recorded here)."""
        i = cmd.index
        if i is None or not 0 <= i < self.n:
            return False
        if isinstance(cmd, Takeover):
            self.mode[i] = _HOLD
            self.goal_m[i] = np.asarray(ally_pos_m, dtype=float).reshape(-1, 2)[i]
        elif isinstance(cmd, Vel):
            self.mode[i] = _VEL
            self.vel[i] = (cmd.speed_ratio, cmd.angle_rad)
        elif isinstance(cmd, Goto):
            self.mode[i] = _GOTO
            self.goal_m[i] = (cmd.x_m, cmd.y_m)
        elif isinstance(cmd, Intercept):
            self.mode[i] = _INTERCEPT
            self.range_m[i] = cmd.range_m
        elif isinstance(cmd, Reward) and cmd.approach:
            self.judged[i] = True
        elif isinstance(cmd, Assign):
            self.designation[i] = cmd.target
            self.locked[i] = NO_TRACK
            if self.mode[i] != _INTERCEPT:  # an intercept flies at whatever D's target is
                self.mode[i] = _FREE
        elif isinstance(cmd, Unassign):
            self.designation[i] = None
            self.locked[i] = NO_TRACK
        elif isinstance(cmd, Release):
            self.designation[i] = None
            self.locked[i] = NO_TRACK
            self.mode[i] = _FREE
            self.judged[i] = False
        else:
            return False
        return True

    def in_force(self) -> list[str]:
        """The standing orders, one short text per drone that has one: ``D3 vel``, ``D1 -> T2``."""
        out = []
        for i in range(self.n):
            parts = []
            if self.mode[i] != _FREE:
                parts.append({_HOLD: "hold", _VEL: "vel", _GOTO: "goto", _INTERCEPT: "intercept"}[int(self.mode[i])])
            if self.designation[i] is not None:
                parts.append(f"-> T{self.locked[i]}" if self.locked[i] != NO_TRACK else "-> (target)")
            if self.judged[i]:
                parts.append("judged")
            if parts:
                out.append(f"D{i + 1} " + " ".join(parts))
        return out

    @property
    def flown(self) -> np.ndarray:
        """(N,) bool: the operator flies these drones (takeover, vel, goto, an engaged intercept)."""
        return ((self.mode != _FREE) & (self.mode != _INTERCEPT)) | self.engaged

    @property
    def designated(self) -> np.ndarray:
        """(N,) bool: the operator chose these drones' target."""
        return np.array([d is not None for d in self.designation], dtype=bool)

    def targets(
        self,
        track_ids: np.ndarray,
        track_pos_m: np.ndarray,
        *,
        confirmed: np.ndarray | None = None,
        center_m: Sequence[float] = (3000.0, 3000.0),
    ) -> np.ndarray:
        """(N,) the track id each designation points at this tick, -1 where none (or none fits)."""
        ids = np.asarray(track_ids, dtype=np.int64).reshape(-1)
        alive = np.isin(self.locked, ids) & (self.locked != NO_TRACK)
        for i in np.flatnonzero(~alive & self.designated):  # only the drones whose track is gone
            tid = resolve_track(self.designation[i], ids, track_pos_m, confirmed=confirmed, center_m=center_m)
            self.locked[i] = NO_TRACK if tid is None else tid
        out = self.locked.copy()
        out[~self.designated] = NO_TRACK
        return out

    def motion(
        self, ally_pos_m: np.ndarray, v_max_m_s: float, dt_s: float, target_m: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """(N, 2) operator (speed ratio, moving angle rad) and (N,) bool where the operator flies.
        ``target_m`` (N, 2): each drone's target position this tick, NaN where it has none (the
        intercepts'; none: no intercept engages)."""
        pos = np.asarray(ally_pos_m, dtype=float).reshape(-1, 2)
        out = np.zeros((self.n, 2))
        self.engaged[:] = False
        icpt = self.mode == _INTERCEPT
        if target_m is not None and icpt.any():
            rel = np.asarray(target_m, dtype=float).reshape(-1, 2) - pos
            d = np.hypot(rel[:, 0], rel[:, 1])
            with np.errstate(invalid="ignore"):
                self.engaged[:] = icpt & (d <= self.range_m)  # NaN (no target) is never within range
            e = self.engaged
            out[e, 0] = np.minimum(1.0, d[e] / max(v_max_m_s * dt_s, 1e-9))
            out[e, 1] = np.arctan2(rel[e, 1], rel[e, 0])
        to = self.goal_m - pos
        dist = np.hypot(to[:, 0], to[:, 1])
        seek = (self.mode == _GOTO) | (self.mode == _HOLD)
        out[seek, 0] = np.minimum(1.0, dist[seek] / max(v_max_m_s * dt_s, 1e-9))
        out[seek, 1] = np.arctan2(to[seek, 1], to[seek, 0])
        vel = self.mode == _VEL
        out[vel] = self.vel[vel]
        return out, self.flown

    def to_supervisor(
        self,
        supervisor,
        track_ids: np.ndarray,
        track_pos_m: np.ndarray,
        ally_pos_m: np.ndarray,
        *,
        v_max_m_s: float,
        dt_s: float,
        confirmed: np.ndarray | None = None,
        center_m: Sequence[float] = (3000.0, 3000.0),
        last_target_id: np.ndarray | None = None,
    ) -> None:
        """Write this tick's operator orders into a ``policies.supervision.Supervisor``.

        The standing orders own the supervisor's operator orders: every drone's target and
        motion order is set from them (none where the operator gave none), in arrays. An
        intercept flies at the drone's designated track, else at ``last_target_id`` (N,), the
        track the stack gave it on the tick before (-1: none).
        """
        if supervisor.orders.target_id.shape[0] != self.n:
            supervisor.resize(self.n)
        o = supervisor.orders
        o.target_id[:] = self.targets(track_ids, track_pos_m, confirmed=confirmed, center_m=center_m)
        o.assign_until_t_s[:] = np.inf
        target_m = None
        if (self.mode == _INTERCEPT).any():
            ids = np.asarray(track_ids, dtype=np.int64).reshape(-1)
            want = o.target_id.copy()
            if last_target_id is not None and len(last_target_id) == self.n:
                want = np.where(want == NO_TRACK, last_target_id, want)
            row = index_rows(ids, want)  # -1 where the track is gone (or none: no id is -1)
            target_m = np.full((self.n, 2), np.nan)
            found = row >= 0
            target_m[found] = np.asarray(track_pos_m, dtype=float).reshape(-1, 2)[row[found]]
        motion, flown = self.motion(ally_pos_m, v_max_m_s, dt_s, target_m)
        o.motion[flown] = motion[flown]
        o.motion_on[:] = flown
        o.motion_until_t_s[:] = np.inf
