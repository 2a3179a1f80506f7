"""Tracking metrics: GOSPA and OSPA, and the figures of a run scored against the truth.

GOSPA (Rahmathullah, Garcia-Fernandez and Svensson 2017) with ``alpha = 2``, cut-off ``c`` and
order ``p`` between the truth set X (n points) and the estimate Y (m points):

    GOSPA = ( min_gamma sum_{(i,j) in gamma} d(x_i, y_j)^p + c^p / 2 (n + m - 2 |gamma|) )^(1/p)

over partial assignments ``gamma`` whose pairs have ``d < c``; it splits into localisation,
missed (``c^p/2`` each) and false (``c^p/2`` each) parts. OSPA (Schuhmacher, Vo and Vo 2008),
for ``n <= m``:

    OSPA = ( (min_pi sum_i min(d(x_i, y_pi(i)), c)^p + c^p (m - n)) / m )^(1/p)

Both assignments are solved with ``scipy.optimize.linear_sum_assignment`` on ``min(d, c)^p``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment


def _dist(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    x = np.asarray(x, dtype=float).reshape(-1, 2)
    y = np.asarray(y, dtype=float).reshape(-1, 2)
    return np.linalg.norm(x[:, None, :] - y[None, :, :], axis=2)


def match(x: np.ndarray, y: np.ndarray, c: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Optimal pairs (i, j, d) between X and Y with ``d < c`` (the GOSPA assignment)."""
    d = _dist(x, y)
    if d.size == 0:
        e = np.zeros(0, dtype=np.int64)
        return e, e, np.zeros(0)
    i, j = linear_sum_assignment(np.minimum(d, c))
    ok = d[i, j] < c
    return i[ok], j[ok], d[i[ok], j[ok]]


@dataclass(frozen=True)
class Gospa:
    """GOSPA and its decomposition (each part already raised to the power p)."""

    gospa: float
    localisation: float  # sum of d^p over the assigned pairs
    missed: int
    false: int


def gospa(x: np.ndarray, y: np.ndarray, c: float = 50.0, p: float = 2.0) -> Gospa:
    """GOSPA with alpha = 2 between truth ``x`` (n, 2) and estimate ``y`` (m, 2)."""
    x = np.asarray(x, dtype=float).reshape(-1, 2)
    y = np.asarray(y, dtype=float).reshape(-1, 2)
    i, j, d = match(x, y, c)
    loc = float((d**p).sum())
    missed, false = x.shape[0] - i.size, y.shape[0] - j.size
    total = loc + c**p / 2.0 * (missed + false)
    return Gospa(total ** (1.0 / p), loc, int(missed), int(false))


def ospa(x: np.ndarray, y: np.ndarray, c: float = 50.0, p: float = 2.0) -> float:
    """OSPA between ``x`` and ``y``: 0 when both are empty, ``c`` when exactly one is."""
    x = np.asarray(x, dtype=float).reshape(-1, 2)
    y = np.asarray(y, dtype=float).reshape(-1, 2)
    n, m = x.shape[0], y.shape[0]
    if n == 0 and m == 0:
        return 0.0
    if n == 0 or m == 0:
        return float(c)
    if n > m:
        x, y, n, m = y, x, m, n
    d = np.minimum(_dist(x, y), c) ** p
    i, j = linear_sum_assignment(d)
    return float(((d[i, j].sum() + c**p * (m - n)) / m) ** (1.0 / p))


class Scorer:
    """Scores confirmed tracks against the truth tick by tick; ``figures()`` gives the totals.

    Figures (c, p of GOSPA; matching is the GOSPA assignment, pairs closer than c):

    - ``gospa_mean``: mean GOSPA of the confirmed tracks per tick;
    - ``track_rmse_m`` / ``raw_rmse_m``: position RMSE of the confirmed tracks matched to an
      enemy, and of every raw detection of those same enemies in those same ticks;
      ``rmse_ratio`` the quotient;
    - ``track_rmse_detected_m`` / ``rmse_ratio_detected``: the same over the track-ticks whose
      enemy was detected in that tick (like for like with the raw detections; coasting excluded);
    - ``confirmed_within_3``: fraction of enemies with a matched confirmed track at most
      ``confirm_within`` ticks after their first detection;
    - ``false_track_rate``: confirmed track-ticks matched to no enemy / confirmed track-ticks;
    - ``missed_target_rate``: enemy-ticks with a detection but no matched confirmed track / enemy-ticks with a detection;
    - ``ally_track_ticks``: confirmed track-ticks whose detections in that tick were all caused
      by allies and that are not within ``ally_m`` of an enemy (an ally tracked as an enemy;
      an ally intercepting an enemy, its detection swapped with the enemy's, is not), when the
      tracker's per-detection assignment is given; otherwise the geometric ``near_ally_track_ticks``;
    - ``ally_detections_on_tracks``: detections caused by allies that went to a track (any);
    - ``near_ally_track_ticks``: confirmed track-ticks within ``ally_m`` of an ally and not
      within ``ally_m`` of any enemy (includes the ghost of a drone just neutralized next to
      the ally that got it, for the few ticks until its track goes);
    - ``id_changes``: changes of the matched track id of an enemy between its matched ticks;
    - ``payload_accuracy``, ``gcs_accuracy``: of matched tracks that report a payload / of all matched tracks.
    """

    def __init__(self, c: float = 50.0, p: float = 2.0, ally_m: float = 10.0, confirm_within: int = 3) -> None:
        self.c, self.p, self.ally_m, self.confirm_within = c, p, ally_m, confirm_within
        self.k = 0
        self.g_sum = 0.0
        self.se_track = self.se_raw = self.se_det = 0.0
        self.n_track = self.n_raw = self.n_det = 0
        self.conf_tt = self.false_tt = self.det_et = self.missed_et = self.ally_tt = self.ally_near_tt = 0
        self.ally_dets_on_tracks = 0
        self.by_cause = False
        self.first_det: dict[int, int] = {}
        self.first_match: dict[int, int] = {}
        self.last_id: dict[int, int] = {}
        self.id_changes = 0
        self.pay_n = self.pay_ok = self.gcs_n = self.gcs_ok = 0

    def add(
        self,
        tr,
        enemy_pos_m,
        enemy_index,
        enemy_payload,
        enemy_gcs,
        ally_pos_m,
        det_pos_m,
        det_truth_kind,
        det_truth_index,
        det_track=None,
    ) -> None:
        """One tick: confirmed ``tr`` (a ``Tracks``), the flying enemies and the tick's detections
        with their causes; ``det_track`` (the tracker's ``last_detection_track``, same order as the
        detections) scores friend-or-foe by cause."""
        k = self.k
        self.k += 1
        c, p = self.c, self.p
        truth = np.asarray(enemy_pos_m, dtype=float).reshape(-1, 2)
        self.g_sum += gospa(truth, tr.pos_m, c, p).gospa
        i, j, d = match(truth, tr.pos_m, c)
        self.se_track += float((d**2).sum())
        self.n_track += d.size
        self.conf_tt += len(tr)
        self.false_tt += len(tr) - j.size
        is_enemy = np.asarray(det_truth_kind) == 1
        row_of_enemy = {int(e): r for r, e in enumerate(enemy_index)}
        matched_rows = set(int(r) for r in i)
        if is_enemy.any():
            ei = np.asarray(det_truth_index)[is_enemy]
            seen_now = np.isin(np.asarray(enemy_index)[i], ei)
            self.se_det += float((d[seen_now] ** 2).sum())
            self.n_det += int(seen_now.sum())
            rows = np.array([row_of_enemy.get(int(e), -1) for e in ei])
            sel = np.array([r in matched_rows for r in rows], dtype=bool)
            if sel.any():
                err = np.asarray(det_pos_m)[is_enemy][sel] - truth[rows[sel]]
                self.se_raw += float((err**2).sum())
                self.n_raw += int(sel.sum())
            seen = np.unique(ei)
            for e in seen:
                self.first_det.setdefault(int(e), k)
            seen_rows = {row_of_enemy[int(e)] for e in seen if int(e) in row_of_enemy}
            self.det_et += len(seen_rows)
            self.missed_et += len(seen_rows - matched_rows)
        for r, m in zip(i, j):
            e = int(enemy_index[r])
            self.first_match.setdefault(e, k)
            tid = int(tr.ids[m])
            if e in self.last_id and self.last_id[e] != tid:
                self.id_changes += 1
            self.last_id[e] = tid
            if tr.payload[m] >= 0:
                self.pay_n += 1
                self.pay_ok += int(tr.payload[m] == enemy_payload[r])
            self.gcs_n += 1
            self.gcs_ok += int(bool(tr.gcs_controlled[m]) == bool(enemy_gcs[r]))
        allies = np.asarray(ally_pos_m, dtype=float).reshape(-1, 2)
        if len(tr) and allies.shape[0]:
            da = _dist(tr.pos_m, allies).min(axis=1)
            de = _dist(tr.pos_m, truth).min(axis=1) if truth.shape[0] else np.full(len(tr), np.inf)
            self.ally_near_tt += int(((da < self.ally_m) & (de >= self.ally_m)).sum())
        if det_track is not None and len(det_track) == len(det_truth_kind):
            self.by_cause = True
            kinds = np.asarray(det_truth_kind)
            on = det_track >= 0
            self.ally_dets_on_tracks += int((on & (kinds == 0)).sum())
            if on.any() and len(tr):
                ids, inv = np.unique(det_track[on], return_inverse=True)
                n_all = np.bincount(inv)
                n_ally = np.bincount(inv, weights=kinds[on] == 0)
                ally_only = set(ids[n_ally == n_all].tolist())
                fed = np.array([int(i) in ally_only for i in tr.ids], dtype=bool)
                if fed.any():
                    de = _dist(tr.pos_m[fed], truth).min(axis=1) if truth.shape[0] else np.full(int(fed.sum()), np.inf)
                    self.ally_tt += int((de >= self.ally_m).sum())

    def figures(self) -> dict:
        within = [
            int(e in self.first_match and self.first_match[e] - self.first_det[e] <= self.confirm_within)
            for e in self.first_det
        ]
        track_rmse = float(np.sqrt(self.se_track / max(self.n_track, 1)))
        raw_rmse = float(np.sqrt(self.se_raw / max(self.n_raw, 1)))
        det_rmse = float(np.sqrt(self.se_det / max(self.n_det, 1)))
        nan = float("nan")
        return {
            "ticks": self.k,
            "gospa_mean": self.g_sum / max(self.k, 1),
            "track_rmse_m": track_rmse,
            "raw_rmse_m": raw_rmse,
            "rmse_ratio": track_rmse / raw_rmse if raw_rmse > 0 else nan,
            "track_rmse_detected_m": det_rmse,
            "rmse_ratio_detected": det_rmse / raw_rmse if raw_rmse > 0 else nan,
            "confirmed_within_3": float(np.mean(within)) if within else nan,
            "enemies_detected": len(self.first_det),
            "false_track_rate": self.false_tt / max(self.conf_tt, 1),
            "missed_target_rate": self.missed_et / max(self.det_et, 1),
            "ally_track_ticks": self.ally_tt if self.by_cause else self.ally_near_tt,
            "ally_detections_on_tracks": self.ally_dets_on_tracks if self.by_cause else float("nan"),
            "near_ally_track_ticks": self.ally_near_tt,
            "id_changes": self.id_changes,
            "payload_accuracy": self.pay_ok / self.pay_n if self.pay_n else nan,
            "gcs_accuracy": self.gcs_ok / self.gcs_n if self.gcs_n else nan,
        }


def run_figures(ticks, tracker, c: float = 50.0, p: float = 2.0, ally_m: float = 10.0, confirm_within: int = 3) -> dict:
    """Run ``tracker`` over recorded ticks (``estimator.scenario_run.TickData``) and score it (``Scorer``)."""
    sc = Scorer(c, p, ally_m, confirm_within)
    for td in ticks:
        tr = tracker.step(td.t_s, td.scans, td.ally_pos_m).confirmed_only()
        sc.add(
            tr,
            td.enemy_pos_m,
            td.enemy_index,
            td.enemy_payload,
            td.enemy_gcs,
            td.ally_pos_m,
            td.det_pos_m,
            td.det_truth_kind,
            td.det_truth_index,
            getattr(tracker, "last_detection_track", None),
        )
    return sc.figures()
