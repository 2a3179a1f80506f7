"""The tracks' life cycle: confirmation, deletion, merging, and what a snapshot reports.

Per tick, for every track (``life_cycle``):

- M-of-N confirmation: ``hist`` keeps whether the track was hit in each of the last N ticks; it
  is confirmed (for good) once ``M`` of them were hits;
- deleted when its state is not finite or its position spread passes ``max_var_m2``, when it is
  tentative and N ticks old, when it is confirmed and has coasted ``max_coast_s`` without an
  update, after ``rf_max_misses`` ticks in a row in which it was GCS-controlled, an RF sensor
  was within ``rf_range_m`` and did not hear it, and after ``gr_max_misses`` ticks in a row in
  which it lay inside a ground radar's beam (``ground_radar_beams``, ``in_beam``) and got no
  detection (0: no such test);
- merged into a better duplicate (``duplicates``): two live tracks of moderate spread whose
  positions and velocities are within ``merge_chi2`` of each other under the sum of their
  covariances (plus ``merge_pos_var_m2`` / ``merge_vel_var_m2``); the one with fewer hits (then
  the younger, the larger id) goes.

A snapshot (``snapshot``) reports a confirmed track as confirmed only while its position spread
is within ``confirmed_max_pos_std_m`` and, for a track seen only by onboard sensors, while it
was updated within ``confirmed_coast_onboard_s``.

The compiled kernels are in ``estimator/kernels/lifecycle.py`` (the duplicate search on a grid
of cells instead of every pair).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from estimator.classify import payload_of
from estimator.gating import mahalanobis2, max_eig, pos_cov
from estimator.types import Detections, SensorCodes, TrackStates
from sim_vehicles.compiled import kernel


class LifeRules(NamedTuple):
    """The life cycle's parameters (``TrackerConfig``'s, the sensor ranges of the world)."""

    confirm_n: int
    confirm_m: int
    max_var_m2: float
    max_coast_s: float
    rf_max_misses: int
    rf_range_m: float
    gr_max_misses: int
    gr_range_m: float
    beam_margin_rad: float  # a track counts as inside a beam this far inside its edges
    merge_chi2: float  # 0: no merging
    merge_pos_var_m2: float
    merge_vel_var_m2: float
    wide_m2: float  # tracks wider than this are not searched for duplicates


class ReportRules(NamedTuple):
    """What a snapshot reports: the payload once this probable, confirmed tracks within these."""

    confident_prob: float
    max_var_m2: float
    coast_onboard_s: float


class Snapshot(NamedTuple):
    """The arrays of a ``Tracks`` snapshot (copies of the tracker's)."""

    ids: np.ndarray
    pos_m: np.ndarray
    vel_m_s: np.ndarray
    cov: np.ndarray
    payload: np.ndarray
    confirmed: np.ndarray
    gcs: np.ndarray
    age: np.ndarray
    hits: np.ndarray
    t_hit: np.ndarray


def _wrap(a: np.ndarray) -> np.ndarray:
    """Angles to ``[-pi, pi)``."""
    return (a + np.pi) % (2 * np.pi) - np.pi


@kernel("estimator.kernels.lifecycle:ground_radar_beams")
@np.errstate(all="ignore")  # as the kernel: inf and NaN, no warnings
def ground_radar_beams(dets: Detections, codes: SensorCodes) -> np.ndarray:
    """Per ground-radar scan with at least 3 detections, in scan order: its sensor position, the
    centre of its detections' bearings (the direction of their mean unit vector) and their angular
    extent about it, as rows ``[x, y, centre, lo, hi]`` (B, 5)."""
    gr = np.flatnonzero(dets.kind == codes.ground_radar)
    scan = dets.scan[gr]
    n_scan = int(dets.scan.max()) + 1 if dets.scan.size else 0
    dp = dets.pos_m[gr] - dets.sensor_pos_m[gr]
    bearing = np.arctan2(dp[:, 1], dp[:, 0])
    count = np.bincount(scan, minlength=n_scan)
    sin_sum = np.bincount(scan, np.sin(bearing), n_scan)  # summed in detection order
    cos_sum = np.bincount(scan, np.cos(bearing), n_scan)
    beam_scans = np.flatnonzero(count >= 3)
    centre = np.arctan2(sin_sum[beam_scans] / count[beam_scans], cos_sum[beam_scans] / count[beam_scans])
    row = np.full(n_scan, -1)  # each scan's beam
    row[beam_scans] = np.arange(beam_scans.size)
    of_beam = row[scan] >= 0
    rel = _wrap(bearing[of_beam] - centre[row[scan[of_beam]]])  # bearings about the centre
    lo, hi = np.full(beam_scans.size, np.inf), np.full(beam_scans.size, -np.inf)
    np.minimum.at(lo, row[scan[of_beam]], rel)
    np.maximum.at(hi, row[scan[of_beam]], rel)
    scans_seen, first = np.unique(scan, return_index=True)  # each scan's first detection: its sensor's position
    sensor = dets.sensor_pos_m[gr[first[np.searchsorted(scans_seen, beam_scans)]]]
    return np.column_stack((sensor.reshape(-1, 2), centre, lo, hi))


def in_beam(pos_m: np.ndarray, beams: np.ndarray, max_range_m: float, margin_rad: float) -> np.ndarray:
    """Positions inside a beam of ``ground_radar_beams``: ``margin_rad`` inside its edges, within
    ``max_range_m`` of its radar."""
    out = np.zeros(pos_m.shape[0], dtype=bool)
    for sx, sy, centre, lo, hi in beams:
        dx, dy = pos_m[:, 0] - sx, pos_m[:, 1] - sy
        rel = _wrap(np.arctan2(dy, dx) - centre)
        out |= (lo + margin_rad <= rel) & (rel <= hi - margin_rad) & (np.hypot(dx, dy) <= max_range_m)
    return out


def duplicates(
    states: TrackStates, alive: np.ndarray, hits: np.ndarray, ids: np.ndarray, rules: LifeRules
) -> np.ndarray:
    """The tracks close in position and velocity to a better one (more hits, then older), among
    the ``alive`` tracks of finite spread no wider than ``rules.wide_m2``: every pair tested."""
    x, p = states
    lam = max_eig(pos_cov(p))
    ok = alive & np.isfinite(lam) & (lam <= rules.wide_m2)
    i, j = np.nonzero(np.triu(ok[:, None] & ok[None, :], k=1))
    s = pos_cov(p[i]) + pos_cov(p[j])  # S = P_i + P_j + the merge variance, position block
    s[:, 0] += rules.merge_pos_var_m2
    s[:, 2] += rules.merge_pos_var_m2
    d2, _ = mahalanobis2(x[i, :2] - x[j, :2], s)
    v = np.stack(
        (
            p[i, 2, 2] + p[j, 2, 2] + rules.merge_vel_var_m2,
            p[i, 2, 3] + p[j, 2, 3],
            p[i, 3, 3] + p[j, 3, 3] + rules.merge_vel_var_m2,
        ),
        axis=1,
    )  # the velocity block
    v2, _ = mahalanobis2(x[i, 2:] - x[j, 2:], v)
    close = (d2 <= rules.merge_chi2) & (v2 <= rules.merge_chi2)
    i, j = i[close], j[close]
    j_better = (hits[j] > hits[i]) | ((hits[j] == hits[i]) & (ids[j] < ids[i]))
    out = np.zeros(x.shape[0], dtype=bool)
    out[np.where(j_better, i, j)] = True
    return out


@kernel("estimator.kernels.lifecycle:life_cycle")
@np.errstate(all="ignore")  # as the kernel: inf and NaN, no warnings
def life_cycle(
    cols: np.ndarray, states: TrackStates, rf_sensor_pos_m: np.ndarray, beams: np.ndarray, t_s: float, rules: LifeRules
) -> tuple[np.ndarray, int, int]:
    """One tick of the life cycle at ``t_s``: the counters of ``cols`` updated in place; returns
    ``keep`` (the tracks that live on), how many were merged and how many deleted in all."""
    x, p = states
    hit = cols["hit_now"]
    cols["hist"][:] = ((cols["hist"] << 1) | hit) & ((1 << rules.confirm_n) - 1)
    cols["age"][:] += 1
    cols["hits"][:] += hit
    cols["confirmed"][:] |= np.bitwise_count(cols["hist"]) >= rules.confirm_m
    keep = np.isfinite(x).all(axis=1) & np.isfinite(p).all(axis=(1, 2))
    keep &= max_eig(pos_cov(p)) <= rules.max_var_m2
    keep &= cols["confirmed"] | (cols["age"] < rules.confirm_n)
    keep &= ~cols["confirmed"] | (t_s - cols["t_hit"] <= rules.max_coast_s)
    if rules.rf_max_misses > 0:
        expected = cols["gcs"] & ~cols["rf_now"] & (rf_sensor_pos_m.shape[0] > 0)
        if rf_sensor_pos_m.shape[0]:  # an RF sensor in range
            dx = x[:, None, 0] - rf_sensor_pos_m[None, :, 0]
            dy = x[:, None, 1] - rf_sensor_pos_m[None, :, 1]
            expected &= ~(np.sqrt(dx * dx + dy * dy).min(axis=1) > rules.rf_range_m)
        cols["rf_miss"][:] = np.where(cols["rf_now"], 0, cols["rf_miss"] + expected)
        keep &= cols["rf_miss"] < rules.rf_max_misses
    if rules.gr_max_misses > 0:
        inside = in_beam(x[:, :2], beams, rules.gr_range_m, rules.beam_margin_rad)
        cols["gr_miss"][:] = np.where(hit, 0, cols["gr_miss"] + inside)
        keep &= cols["gr_miss"] < rules.gr_max_misses
    merged = 0
    if rules.merge_chi2 > 0 and x.shape[0] >= 2:
        dup = duplicates(states, keep, cols["hits"], cols["ids"], rules)
        merged = int(dup.sum())
        keep &= ~dup
    return keep, merged, int((~keep).sum())


def reported_confirmed(cols: np.ndarray, p: np.ndarray, t_s: float, rules: ReportRules) -> np.ndarray:
    """The confirmed tracks reported as such: position spread within ``rules.max_var_m2``, and, for
    tracks seen only by onboard sensors, updated within ``rules.coast_onboard_s``."""
    coasting = cols["onboard"] & (t_s - cols["t_hit"] > rules.coast_onboard_s)
    return cols["confirmed"] & (max_eig(pos_cov(p)) <= rules.max_var_m2) & ~coasting


@kernel("estimator.kernels.lifecycle:snapshot")
@np.errstate(all="ignore")  # as the kernel: inf and NaN, no warnings
def snapshot(cols: np.ndarray, states: TrackStates, prob: np.ndarray, t_s: float, rules: ReportRules) -> Snapshot:
    """The arrays of the tracks' snapshot at ``t_s`` (``prob``: the payload class probabilities)."""
    x, p = states
    return Snapshot(
        cols["ids"].copy(),
        x[:, :2].copy(),
        x[:, 2:].copy(),
        p.copy(),
        payload_of(prob, rules.confident_prob),
        reported_confirmed(cols, p, t_s, rules),
        cols["gcs"].copy(),
        cols["age"].copy(),
        cols["hits"].copy(),
        cols["t_hit"].copy(),
    )
