"""The learned tactics layer: a network that scores every (ally, track) pair, and the assignment
solved from those scores.

The paper builds each layer of its hierarchy in three steps and, "for simplicity", learns only
the drone layer; this is the tactics layer built the same way. One small network scores a pair
from what the station knows of it on tracks (``pair_features``; never truth), so the same
weights serve 5 drones against 3 tracks and 50 against 100: the network sees one pair at a time.
The assignment maximises the total score in rounds (``estimator.association.assign_rounds``, the
``threat`` tactic's solver): every track gets a drone, then the remaining drones double up.

The features of pair (i, j), ``PAIR_FEATURES`` in order (distances in km, speeds in 10 m/s, times
in 300 s, each capped so that a feature stays of order 1):

    rel_x, rel_y          track j's position less drone i's
    vel_x, vel_y          track j's velocity
    range                 |rel|
    intercept             drone i's intercept time on j at its top speed (``tactics.intercept_time``), capped at 3
    area_dist             track j's distance to the restricted area's edge
    closing               j's speed toward the area's centre (from its velocity)
    time_to_area          the ``threat`` tactic's tta_j (closing at least v_min), capped at 3
    trend                 how fast j's distance to the area fell over the last ``trend_window_s`` (observed, not from the filter's velocity)
    payload_0..3, payload_unknown     j's payload class, one-hot (unknown until identified)
    controlled            j is seen by an RF sensor (it is flown from a GCS: jamming and hacking work)
    chasers               how many drones pursued j at the last decision, over the team's size
    current               j is drone i's current target
    quality               j's position error (RMS, in 100 m), capped at 3
    ally_area_dist        drone i's own distance to the area's centre
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import numpy as np
import torch
from torch import nn

from estimator import association
from policies.tactics import TACTICS, Tactic, ThreatKnobs, ThreatParams, _value_and_tta, intercept_rows
from policies.tracks import TrackArrays, TrendWatch
from sim_vehicles.errors import UserError
from sim_vehicles.params import WorldParams

PAIR_FEATURES = (
    "rel_x",
    "rel_y",
    "vel_x",
    "vel_y",
    "range",
    "intercept",
    "area_dist",
    "closing",
    "time_to_area",
    "trend",
    "payload_0",
    "payload_1",
    "payload_2",
    "payload_3",
    "payload_unknown",
    "controlled",
    "chasers",
    "current",
    "quality",
    "ally_area_dist",
)
N_FEATURES = len(PAIR_FEATURES)
TACTIC_CHOICES = (*TACTICS, "learned")
KM, SPEED, TIME, CAP = 1000.0, 10.0, 300.0, 3.0


def pair_features(
    ally_pos_m: np.ndarray,
    tracks: TrackArrays,
    current_ids: np.ndarray,
    trend_m_s: np.ndarray,
    knobs: ThreatKnobs,
) -> np.ndarray:
    """The (N, K, N_FEATURES) float32 features of every pair of the N drones at ``ally_pos_m`` and
    the K tracks (the module's docstring), with each drone's current target ``current_ids`` (N,)
    (-1 none) and each track's observed closing trend ``trend_m_s`` (K,)."""
    n, k = ally_pos_m.shape[0], len(tracks)
    out = np.zeros((n, k, N_FEATURES), dtype=np.float32)
    if n == 0 or k == 0:
        return out
    rows = tracks.rows
    area = np.array([knobs.area_x_m, knobs.area_y_m])
    rel = rows.pos_m[None, :, :] - ally_pos_m[:, None, :]
    vel = np.broadcast_to(rows.vel_m_s[None, :, :], rel.shape)
    tau = intercept_rows(rel.reshape(-1, 2), np.ascontiguousarray(vel).reshape(-1, 2), knobs.speed_m_s).reshape(n, k)
    to_area = rows.pos_m - area
    dist = np.hypot(to_area[:, 0], to_area[:, 1])
    closing = -(rows.vel_m_s * to_area).sum(axis=1) / np.maximum(dist, 1e-9)
    _, tta = _value_and_tta(rows, knobs)
    chasers = np.array([(current_ids == tid).sum() for tid in rows.ids.tolist()], dtype=float)
    out[..., 0:2] = rel / KM
    out[..., 2:4] = vel / SPEED
    out[..., 4] = np.hypot(rel[..., 0], rel[..., 1]) / KM
    out[..., 5] = np.minimum(tau / TIME, CAP)
    out[..., 6] = (np.maximum(dist - knobs.area_radius_m, 0.0) / KM)[None, :]
    out[..., 7] = (closing / SPEED)[None, :]
    out[..., 8] = np.minimum(tta / TIME, CAP)[None, :]
    out[..., 9] = (np.asarray(trend_m_s, dtype=float) / SPEED)[None, :]
    cls = np.where(rows.payload >= 0, rows.payload, 4)
    out[:, np.arange(k), 10 + cls] = 1.0
    out[..., 15] = rows.gcs_controlled[None, :]
    out[..., 16] = (chasers / max(n, 1))[None, :]
    out[..., 17] = current_ids[:, None] == rows.ids[None, :]
    out[..., 18] = np.minimum(rows.pos_std_m / 100.0, CAP)[None, :]
    a = ally_pos_m - area
    out[..., 19] = (np.hypot(a[:, 0], a[:, 1]) / KM)[:, None]
    return out


class PairScorer(nn.Module):
    """score(pair features) -> one number per pair; (..., N_FEATURES) -> (...)."""

    def __init__(self, hidden: int = 64) -> None:
        super().__init__()
        self.hidden = hidden
        self.net = nn.Sequential(
            nn.Linear(N_FEATURES, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, 1)
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x).squeeze(-1)


def assign_from_scores(scores: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """The track row of every drone (-1: none) maximising the total score of the drones ``ok``,
    in rounds: every track covered, then doubled up (``association.assign_rounds``)."""
    n = scores.shape[0]
    free = np.flatnonzero(ok).astype(np.int64)
    if scores.shape[1] == 0 or free.size == 0:
        return np.full(n, -1, dtype=np.int64)
    okay, rows = association.assign_rounds(np.ascontiguousarray(-scores, dtype=float), free)
    if not okay:
        raise ValueError("learned tactic: a pair score is not finite")
    return rows


class LearnedTactic:
    """The tactics layer flown by a ``PairScorer`` (``--tactic learned``): the same ``assign`` and
    ``reset`` as ``policies.tactics.Tactic``. It decides every ``decide_every`` ticks, or at once
    when a drone's target track is gone; in between it keeps its assignment (by track id)."""

    name = "learned"

    def __init__(
        self, scorer: PairScorer, params: WorldParams, *, decide_every: int = 5, prm: ThreatParams = ThreatParams()
    ) -> None:
        self.scorer = scorer.eval()
        self.knobs = prm.knobs(params.v_sr_max_m_s, params.p_ra_m, params.r_ra_m)
        self.dt_s = float(params.dt_s)
        self.decide_every = decide_every
        self.trend = TrendWatch(params.p_ra_m)
        self.choose = None
        """When set (the learner), ``choose(features, ok, greedy_rows, ally_pos_m, tracks)`` returns the rows to fly."""
        self.reset()

    def reset(self) -> None:
        self.current_ids = np.zeros(0, dtype=np.int64)
        self.trend.reset()
        self.t_s = 0.0
        self.ticks = 0
        self.last = None  # (features, ok, rows) of the last decision

    def scores(self, features: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return self.scorer(torch.from_numpy(features)).numpy().astype(float)

    def assign(self, ally_pos_m: np.ndarray, ally_ok: np.ndarray, tracks: TrackArrays) -> np.ndarray:
        n = ally_pos_m.shape[0]
        self.ticks += 1
        self.t_s += self.dt_s
        trend = self.trend.update(self.t_s, tracks)
        if self.current_ids.shape[0] != n:
            self.current_ids = np.full(n, -1, dtype=np.int64)
        held = tracks.index_of(self.current_ids)
        lost = bool(((self.current_ids >= 0) & (held < 0) & ally_ok).any())
        fresh = bool((ally_ok & (self.current_ids < 0)).any()) and len(tracks) > 0
        if not (lost or fresh or (self.ticks - 1) % self.decide_every == 0):
            rows = np.where(ally_ok, held, -1)
            return rows
        feats = pair_features(np.asarray(ally_pos_m, dtype=float), tracks, self.current_ids, trend, self.knobs)
        greedy = assign_from_scores(self.scores(feats), np.asarray(ally_ok, dtype=bool))
        rows = greedy if self.choose is None else self.choose(feats, ally_ok, greedy, ally_pos_m, tracks)
        self.last = (feats, np.asarray(ally_ok, dtype=bool).copy(), rows)
        self.current_ids = np.where(rows >= 0, tracks.ids[np.maximum(rows, 0)] if len(tracks) else -1, -1)
        return rows


def shipped_tactics_path() -> Path:
    """The tactics checkpoint shipped in the package (``--tactic learned`` without a path)."""
    return Path(str(resources.files("policies") / "pretrained" / "tactics.pt"))


def make_tactic(spec: str, params: WorldParams, prm: ThreatParams = ThreatParams()) -> Tactic | LearnedTactic:
    """The tactics layer named by ``spec``: ``closest``, ``threat``, ``learned`` (the shipped
    checkpoint) or ``learned:PATH`` (``--tactic learned --tactic-policy PATH``)."""
    if spec == "learned" or spec.startswith("learned:"):
        path = spec.partition(":")[2] or shipped_tactics_path()
        if not spec.partition(":")[2] and not Path(path).is_file():
            raise UserError(
                "--tactic learned: no tactics checkpoint is shipped yet; train one (cuas train --layer tactics) "
                "and pass it with --tactic-policy PATH"
            )
        return LearnedTactic(load_tactics(path), params, prm=prm)
    if spec not in TACTICS:
        raise UserError(f"--tactic {spec!r}: not one of {', '.join(TACTIC_CHOICES)}")
    return Tactic(spec, params.v_sr_max_m_s, params.p_ra_m, params.r_ra_m, prm)


def tactic_spec(tactic: str, tactic_policy: str | None) -> str:
    """``--tactic`` and ``--tactic-policy`` as one spec (``make_tactic``); a policy with another tactic is an error."""
    if tactic_policy is None:
        return tactic
    if tactic != "learned":
        raise UserError(f"--tactic-policy {tactic_policy}: only with --tactic learned (not {tactic})")
    return f"learned:{tactic_policy}"


# -- checkpoints -------------------------------------------------------------------------------

TACTICS_KIND = "cuas-tactics"


def save_tactics(path: str | Path, scorer: PairScorer, meta: dict) -> None:
    torch.save(
        {
            "kind": TACTICS_KIND,
            "hidden": scorer.hidden,
            "features": PAIR_FEATURES,
            "state": scorer.state_dict(),
            **meta,
        },
        path,
    )


def load_tactics(path: str | Path) -> PairScorer:
    """A tactics checkpoint's scorer; a missing file or one that is not a tactics checkpoint is a
    ``UserError`` (one line)."""
    p = Path(path)
    if not p.is_file():
        raise UserError(f"--tactic-policy {p}: no such file")
    try:
        ck = torch.load(p, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001  (any unreadable file is the user's error)
        raise UserError(f"--tactic-policy {p}: not a checkpoint ({type(exc).__name__})") from None
    if not isinstance(ck, dict) or ck.get("kind") != TACTICS_KIND:
        raise UserError(f"--tactic-policy {p}: not a tactics checkpoint (a drone-layer policy goes to --policy)")
    if tuple(ck.get("features", ())) != PAIR_FEATURES:
        raise UserError(f"--tactic-policy {p}: made for other pair features")
    scorer = PairScorer(int(ck["hidden"]))
    scorer.load_state_dict(ck["state"])
    return scorer


__all__ = [
    "LearnedTactic",
    "PAIR_FEATURES",
    "PairScorer",
    "assign_from_scores",
    "load_tactics",
    "make_tactic",
    "pair_features",
]
