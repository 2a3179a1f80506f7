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
from typing import NamedTuple

import numpy as np
from scipy.optimize import linear_sum_assignment

from estimator import association
from policies.tracks import TrackArrays, TrackRows, index_rows
from sim_vehicles.compiled import kernel

TACTICS = ("closest", "threat")
UNASSIGNED = -1


def intercept_time(rel_m: np.ndarray, target_vel_m_s: np.ndarray, speed_m_s: float) -> np.ndarray:
    """Smallest tau >= 0 with |rel + v tau| = s tau (rel = target - pursuer); inf if none.

    ``rel_m`` (..., 2), ``target_vel_m_s`` broadcastable to it (``intercept_rows`` of the rows).
    """
    rel = np.asarray(rel_m, dtype=float)
    v = np.broadcast_to(np.asarray(target_vel_m_s, dtype=float), rel.shape)
    flat = intercept_rows(
        np.ascontiguousarray(rel.reshape(-1, 2)), np.ascontiguousarray(v.reshape(-1, 2)), float(speed_m_s)
    )
    return flat.reshape(rel.shape[:-1])


@kernel("policies.kernels:intercept_rows")
def intercept_rows(rel_m: np.ndarray, vel_m_s: np.ndarray, speed_m_s: float) -> np.ndarray:
    """The intercept time of every row of ``rel_m`` and ``vel_m_s`` (M, 2) -> (M,): the smallest
    root tau >= 0 of ``(|v|^2 - s^2) tau^2 + 2 (rel . v) tau + |rel|^2 = 0`` (the linear case
    ``tau = -|rel|^2 / (2 rel . v)`` when ``|v| = s``, to 1e-9 of ``s^2``); 0 at the target
    (``|rel|^2 <= 1e-12``); inf when there is none."""
    vx, vy, rx, ry = vel_m_s[:, 0], vel_m_s[:, 1], rel_m[:, 0], rel_m[:, 1]
    a = (vx * vx + vy * vy) - speed_m_s * speed_m_s
    b = 2.0 * (rx * vx + ry * vy)
    c = rx * rx + ry * ry
    disc = b * b - 4.0 * a * c
    ok = disc >= 0.0
    sq = np.sqrt(np.where(ok, disc, 0.0))
    quad = np.abs(a) > 1e-9
    with np.errstate(divide="ignore", invalid="ignore"):
        r1 = (-b - sq) / (2.0 * a)
        r2 = (-b + sq) / (2.0 * a)
        lin = np.where(b < 0.0, -c / b, np.inf)
    r1 = np.where(ok & quad & (r1 >= 0.0), r1, np.inf)
    r2 = np.where(ok & quad & (r2 >= 0.0), r2, np.inf)
    out = np.where(quad, np.minimum(r1, r2), np.where(np.abs(b) > 0, lin, np.where(c == 0, 0.0, np.inf)))
    out = np.where(c <= 1e-12, 0.0, out)
    return np.where(np.isfinite(out) & (out >= 0.0), out, np.inf)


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

    def knobs(self, speed_m_s: float, p_ra_m, r_ra_m: float) -> ThreatKnobs:
        """These knobs with the drones' top speed and the area, as ``threat_scene`` reads them."""
        return ThreatKnobs(
            speed_m_s=float(speed_m_s),
            area_x_m=float(p_ra_m[0]),
            area_y_m=float(p_ra_m[1]),
            area_radius_m=float(r_ra_m),
            t_ref_s=float(self.t_ref_s),
            v_min_m_s=float(self.v_min_m_s),
            late_penalty_s=float(self.late_penalty_s),
            threat_weight_s=float(self.threat_weight_s),
            hysteresis_s=float(self.hysteresis_s),
            hysteresis_frac=float(self.hysteresis_frac),
            unknown_payload=float(self.unknown_payload),
        )


class ThreatKnobs(NamedTuple):
    """``ThreatParams``, the drones' top speed and the area p_RA, r_RA (``ThreatParams.knobs``)."""

    speed_m_s: float
    area_x_m: float
    area_y_m: float
    area_radius_m: float
    t_ref_s: float
    v_min_m_s: float
    late_penalty_s: float
    threat_weight_s: float
    hysteresis_s: float
    hysteresis_frac: float
    unknown_payload: float


class ThreatScene(NamedTuple):
    """``threat_scene``'s answer: the rounds of assignments start from it."""

    finite: bool  # every position and velocity it reads is finite (else the rest is empty)
    free: np.ndarray  # (F,) rows of the drones that may be assigned
    cost: np.ndarray  # (N, K) c_ij, or (0, 0) with fewer than two tracks or no free drone


def threat_value(
    tracks: TrackArrays, p_ra_m, r_ra_m: float, prm: ThreatParams = ThreatParams()
) -> tuple[np.ndarray, np.ndarray]:
    """(V_j, tta_j) of every track."""
    return _value_and_tta(tracks.rows, prm.knobs(0.0, p_ra_m, r_ra_m))


def _value_and_tta(tracks: TrackRows, knobs: ThreatKnobs) -> tuple[np.ndarray, np.ndarray]:
    """(V_j, tta_j) of every track (the module's docstring)."""
    tx, ty = tracks.pos_m[:, 0] - knobs.area_x_m, tracks.pos_m[:, 1] - knobs.area_y_m
    dist = np.sqrt(tx * tx + ty * ty)
    closing = -(tracks.vel_m_s[:, 0] * tx + tracks.vel_m_s[:, 1] * ty) / np.maximum(dist, 1e-9)
    tta = np.maximum(dist - knobs.area_radius_m, 0.0) / np.maximum(closing, knobs.v_min_m_s)
    w = 1.0 + np.where(tracks.payload >= 0, tracks.payload, knobs.unknown_payload).astype(float)
    return w * (1.0 + knobs.t_ref_s / np.maximum(tta, 1.0)), tta


def threat_cost(ally_pos_m: np.ndarray, tracks: TrackRows, current_row: np.ndarray, knobs: ThreatKnobs) -> np.ndarray:
    """The cost matrix c_ij (N, K) of the module's docstring, with each drone's current target row
    ``current_row`` (N,) (-1, or a row past the tracks: none) for the hysteresis; the intercept
    times are capped at 1e5 s."""
    n, k = ally_pos_m.shape[0], tracks.ids.shape[0]
    value, tta = _value_and_tta(tracks, knobs)
    rel = tracks.pos_m[None, :, :] - ally_pos_m[:, None, :]
    vel = np.broadcast_to(tracks.vel_m_s[None, :, :], rel.shape)
    tau = np.minimum(intercept_rows(rel.reshape(-1, 2), np.ascontiguousarray(vel).reshape(-1, 2), knobs.speed_m_s), 1e5)
    tau = tau.reshape(n, k)
    cost = (tau + np.where(tau >= tta[None, :], knobs.late_penalty_s, 0.0)) - knobs.threat_weight_s * value[None, :]
    held = np.flatnonzero((current_row >= 0) & (current_row < k))
    cols = current_row[held]
    bonus = knobs.hysteresis_s + knobs.hysteresis_frac * knobs.threat_weight_s * value[cols]
    cost[held, cols] = cost[held, cols] - bonus
    return cost


@kernel("policies.kernels:threat_scene")
def threat_scene(
    ally_pos_m: np.ndarray, ally_ok: np.ndarray, tracks: TrackRows, current: np.ndarray, by_id: bool, knobs: ThreatKnobs
) -> ThreatScene:
    """``threat`` up to its rounds of assignments: whether the positions of the drones ``ally_ok``
    and the tracks' positions and velocities are finite, the free drones (the rows of
    ``ally_ok``), and the cost matrix (``threat_cost``) with each drone's current target row
    ``current``, or, when ``by_id``, the row of its current track id ``current``
    (``index_rows``)."""
    finite = bool(
        np.isfinite(ally_pos_m[ally_ok]).all() and np.isfinite(tracks.pos_m).all() and np.isfinite(tracks.vel_m_s).all()
    )
    if not finite:
        return ThreatScene(finite=False, free=np.zeros(0, dtype=np.int64), cost=np.zeros((0, 0)))
    free = np.flatnonzero(ally_ok).astype(np.int64)
    if tracks.ids.shape[0] < 2 or free.shape[0] == 0:
        return ThreatScene(finite=True, free=free, cost=np.zeros((0, 0)))
    rows = index_rows(tracks.ids, current) if by_id else current
    return ThreatScene(finite=True, free=free, cost=threat_cost(ally_pos_m, tracks, rows, knobs))


@kernel("policies.kernels:row_ids")
def row_ids(rows: np.ndarray, track_ids: np.ndarray) -> np.ndarray:
    """The track id of each row of ``rows`` (-1 for -1, and for every row when there are no
    tracks): the tactics' current targets, by id."""
    out = np.full(rows.shape[0], -1, dtype=np.int64)
    if track_ids.shape[0]:
        held = rows >= 0
        out[held] = track_ids[rows[held]]
    return out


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
    knobs: ThreatKnobs | None = None,
) -> np.ndarray:
    """Threat-weighted optimal assignment; ``current_rows`` (N,) is each drone's current target
    row, or ``current_ids`` (N,) its current track id (-1: none; a row is found for it).
    ``knobs``: ``prm.knobs(speed_m_s, p_ra_m, r_ra_m)``, when the caller keeps them."""
    n = ally_pos_m.shape[0]
    ally = np.ascontiguousarray(ally_pos_m, dtype=float).reshape(n, 2)
    ok = np.ascontiguousarray(ally_ok, dtype=bool).reshape(n)
    rows = tracks.rows  # shaped to the tracks (a length that is not theirs is a ValueError)
    by_id = current_ids is not None
    given = current_ids if by_id else current_rows
    cur = (
        np.full(n, UNASSIGNED, dtype=np.int64)
        if given is None
        else np.ascontiguousarray(given, dtype=np.int64).reshape(n)
    )
    knobs = knobs if knobs is not None else prm.knobs(speed_m_s, p_ra_m, r_ra_m)
    scene = threat_scene(ally, ok, rows, cur, by_id, knobs)
    if not scene.finite:
        raise ValueError("threat: a drone or track position or velocity is not finite")
    out = np.full(n, UNASSIGNED, dtype=np.int64)
    free, cost, k = scene.free, scene.cost, rows.ids.shape[0]
    if k == 0 or free.size == 0:
        return out
    if k == 1:  # one track: each round below gives it one more drone, so it gets them all
        out[free] = 0
        return out
    # cover every threat, then double up on the worst: rounds of assignments of the drones
    # still free (estimator.association.assign_rounds: scipy's algorithm, the same pairs; compiled
    # unless CUAS_KERNELS=0)
    ok, rounds = association.assign_rounds(cost, free)
    if ok:
        return rounds
    while free.size:  # a cost that is not finite: scipy's, which refuses what it cannot assign
        rows_, cols = linear_sum_assignment(cost[free])
        out[free[rows_]] = cols
        if rows_.size == free.size:  # every free drone got a track
            break
        keep = np.ones(free.size, dtype=bool)
        keep[rows_] = False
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
        self.knobs = self.prm.knobs(self.speed_m_s, self.p_ra_m, self.r_ra_m)

    def reset(self) -> None:
        self.current_ids = np.zeros(0, dtype=np.int64)

    def assign(self, ally_pos_m: np.ndarray, ally_ok: np.ndarray, tracks: TrackArrays) -> np.ndarray:
        """Track row per drone (UNASSIGNED: none)."""
        n = ally_pos_m.shape[0]
        if self.name == "closest":
            rows = closest(ally_pos_m, ally_ok, tracks)
        else:
            rows = threat(
                ally_pos_m,
                ally_ok,
                tracks,
                speed_m_s=self.speed_m_s,
                p_ra_m=self.p_ra_m,
                r_ra_m=self.r_ra_m,
                prm=self.prm,
                knobs=self.knobs,
                current_ids=self.current_ids if self.current_ids.shape[0] == n else None,
            )
        self.current_ids = row_ids(np.ascontiguousarray(rows, dtype=np.int64), tracks.rows.ids)
        return rows
