"""Tactics layer (paper Section VI): which enemy track each ally drone pursues.

Two rules, both working on tracks (``TrackArrays``), never on truth:

- ``closest``: the paper's closest-enemy rule; every drone pursues the track nearest to it.
- ``threat``: an optimal assignment (``scipy.optimize.linear_sum_assignment``) over a
  threat-weighted cost. Round 1 gives every track one drone (if there are fewer drones than
  tracks, the most threatening tracks are covered); later rounds give the remaining drones to
  the worst threats, one more drone per track per round ("cover every threat, then double up").

Threat of track j (what its value V_j weighs):

    w_j   = 1 + payload_j            (payload unknown: the prior mean 2, so w = 3)
    tta_j = (|p_j - p_RA| - r_RA) / max(closing speed toward p_RA, v_min)   time to the area

(v_min, 3 m/s: a track is assumed to approach at least that fast, because a new track has no
velocity estimate yet and every enemy attacks the area),
    V_j   = w_j * (1 + T_ref / max(tta_j, 1 s))

Cost of drone i on track j (seconds):

    c_ij = tau_ij + P * [tau_ij >= tta_j] - M * V_j * (1 + h [j is i's current target])
           - H * [j is i's current target]

with tau_ij the intercept time of drone i at its top speed against j's constant velocity
(``intercept_time``), P a penalty for an intercept that comes after the track reaches the area,
M a weight large enough that the choice of *which* tracks to cover follows the threat, and H a
hysteresis bonus (H seconds, and h as a fraction of the threat value) that keeps a drone on its
target unless another assignment is clearly better.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from estimator import kernels as estimator_kernels
from policies import kernels
from policies.tracks import TrackArrays

TACTICS = ("closest", "threat")
UNASSIGNED = -1


def intercept_time(rel_m: np.ndarray, target_vel_m_s: np.ndarray, speed_m_s: float) -> np.ndarray:
    """Smallest tau >= 0 with |rel + v tau| = s tau (rel = target - pursuer); inf if none.

    ``rel_m`` (..., 2), ``target_vel_m_s`` broadcastable to it. The roots of
    ``(|v|^2 - s^2) tau^2 + 2 (rel . v) tau + |rel|^2 = 0``, the linear case when
    ``|v| = s``; compiled (``policies.kernels.intercept_rows``).
    """
    rel = np.asarray(rel_m, dtype=float)
    v = np.broadcast_to(np.asarray(target_vel_m_s, dtype=float), rel.shape)
    flat = kernels.intercept_rows(np.ascontiguousarray(rel.reshape(-1, 2)), np.ascontiguousarray(v.reshape(-1, 2)),
                                  float(speed_m_s))
    return flat.reshape(rel.shape[:-1])


@dataclass(frozen=True, kw_only=True)
class ThreatParams:
    """Knobs of the threat-weighted assignment (seconds unless said)."""

    t_ref_s: float = 300.0  # urgency scale in V_j
    v_min_m_s: float = 3.0  # closing speed assumed at least (new tracks have no velocity yet; enemies attack the area)
    late_penalty_s: float = 1e4  # P
    threat_weight_s: float = 1e3  # M
    hysteresis_s: float = 20.0  # H
    hysteresis_frac: float = 0.25  # h
    unknown_payload: float = 2.0  # prior mean payload class of an unidentified track


def threat_value(tracks: TrackArrays, p_ra_m, r_ra_m: float, prm: ThreatParams = ThreatParams()) -> tuple[np.ndarray, np.ndarray]:
    """(V_j, tta_j) of every track."""
    to = tracks.pos_m - np.asarray(p_ra_m, dtype=float)
    dist = np.linalg.norm(to, axis=1)
    closing = -(tracks.vel_m_s * to).sum(axis=1) / np.maximum(dist, 1e-9)
    tta = np.maximum(dist - r_ra_m, 0.0) / np.maximum(closing, prm.v_min_m_s)
    payload = np.where(tracks.payload >= 0, tracks.payload, prm.unknown_payload).astype(float)
    w = 1.0 + payload
    value = w * (1.0 + prm.t_ref_s / np.maximum(tta, 1.0))
    return value, tta


def closest(ally_pos_m: np.ndarray, ally_ok: np.ndarray, tracks: TrackArrays) -> np.ndarray:
    """Row of the nearest track for every drone (UNASSIGNED for drones not ok or no track)."""
    n = ally_pos_m.shape[0]
    out = np.full(n, UNASSIGNED, dtype=np.int64)
    if len(tracks) == 0:
        return out
    d = np.linalg.norm(ally_pos_m[:, None, :] - tracks.pos_m[None, :, :], axis=2)
    out[ally_ok] = d.argmin(axis=1)[ally_ok]
    return out


def threat(
    ally_pos_m: np.ndarray,
    ally_ok: np.ndarray,
    tracks: TrackArrays,
    *,
    speed_m_s: float,
    p_ra_m,
    r_ra_m: float,
    current_rows: np.ndarray | None = None,
    prm: ThreatParams = ThreatParams(),
    current_ids: np.ndarray | None = None,
) -> np.ndarray:
    """Threat-weighted optimal assignment; ``current_rows`` (N,) is each drone's current target
    row, or ``current_ids`` (N,) its current track id (-1: none; a row is found for it)."""
    n = ally_pos_m.shape[0]
    ally = np.ascontiguousarray(ally_pos_m, dtype=float).reshape(n, 2)
    pos = np.ascontiguousarray(tracks.pos_m, dtype=float).reshape(-1, 2)
    vel = np.ascontiguousarray(tracks.vel_m_s, dtype=float).reshape(-1, 2)
    ok = np.ascontiguousarray(ally_ok, dtype=bool).reshape(n)
    if pos.shape[0] != vel.shape[0]:  # the compiled passes read them row by row, unchecked
        raise ValueError(f"threat: {pos.shape[0]} track positions and {vel.shape[0]} velocities")
    by_id = current_ids is not None
    given = current_ids if by_id else current_rows
    cur = np.full(n, UNASSIGNED, dtype=np.int64) if given is None else np.ascontiguousarray(given, dtype=np.int64).reshape(n)
    # compiled: the finiteness check, the free drones, and the threat values, intercept times and
    # cost with its hysteresis (the same arithmetic as the array form in tests/policies/test_kernels.py)
    finite, free, cost = kernels.threat_scene(
        ally, ok, pos, vel, np.ascontiguousarray(tracks.payload, dtype=np.int64).reshape(pos.shape[0]),
        np.ascontiguousarray(tracks.ids, dtype=np.int64).reshape(pos.shape[0]), cur, by_id, float(speed_m_s), float(p_ra_m[0]),
        float(p_ra_m[1]), float(r_ra_m), prm.t_ref_s, prm.v_min_m_s, prm.late_penalty_s, prm.threat_weight_s,
        prm.hysteresis_s, prm.hysteresis_frac, prm.unknown_payload)
    if not finite:
        raise ValueError("threat: a drone or track position or velocity is not finite")
    out = np.full(n, UNASSIGNED, dtype=np.int64)
    if pos.shape[0] == 0 or free.size == 0:
        return out
    if pos.shape[0] == 1:  # one track: each round below gives it one more drone, so it gets them all
        out[free] = 0
        return out
    # cover every threat, then double up on the worst: rounds of assignments of the drones
    # still free, compiled (estimator.kernels.assign_rounds: scipy's algorithm, the same pairs)
    ok, rounds = estimator_kernels.assign_rounds(cost, free)
    if ok:
        return rounds
    while free.size:  # a cost that is not finite: scipy's, which refuses what it cannot assign
        rows, cols = linear_sum_assignment(cost[free])
        out[free[rows]] = cols
        if rows.size == free.size:  # every free drone got a track
            break
        keep = np.ones(free.size, dtype=bool)
        keep[rows] = False
        free = free[keep]
    return out


@dataclass
class Tactic:
    """A tactics rule with its state (the current assignment, by track id, for hysteresis)."""

    name: str
    speed_m_s: float
    p_ra_m: tuple[float, float]
    r_ra_m: float
    prm: ThreatParams = ThreatParams()

    def __post_init__(self) -> None:
        if self.name not in TACTICS:
            raise ValueError(f"tactic {self.name!r}: not one of {', '.join(TACTICS)}")
        self.current_ids = np.zeros(0, dtype=np.int64)

    def reset(self) -> None:
        self.current_ids = np.zeros(0, dtype=np.int64)

    def assign(self, ally_pos_m: np.ndarray, ally_ok: np.ndarray, tracks: TrackArrays) -> np.ndarray:
        """Track row per drone (UNASSIGNED: none)."""
        n = ally_pos_m.shape[0]
        if self.name == "closest":
            rows = closest(ally_pos_m, ally_ok, tracks)
        else:
            rows = threat(ally_pos_m, ally_ok, tracks, speed_m_s=self.speed_m_s, p_ra_m=self.p_ra_m,
                          r_ra_m=self.r_ra_m, prm=self.prm,
                          current_ids=self.current_ids if self.current_ids.shape[0] == n else None)
        self.current_ids = kernels.row_ids(np.ascontiguousarray(rows, dtype=np.int64),
                                           np.ascontiguousarray(tracks.ids, dtype=np.int64))
        return rows
