"""What the policy layers see of the enemy: tracks as arrays (never truth, unless asked for).

``TrackArrays`` is the one input of tactics and of the drone layer. It is built either from the
estimator's tracker output (the default: confirmed tracks only) or, as a development and ablation
option, from the world's truth (``--observation truth``, in-process link only).
"""

from __future__ import annotations

import functools
from collections import deque
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from sim_vehicles.compiled import kernel

UNKNOWN_PAYLOAD = -1


class TrackRows(NamedTuple):
    """The tracks as the compiled passes read them: K rows, each array contiguous and of its dtype."""

    ids: np.ndarray  # (K,) int64
    pos_m: np.ndarray  # (K, 2) float64
    vel_m_s: np.ndarray  # (K, 2) float64
    payload: np.ndarray  # (K,) int64, -1 unknown
    gcs_controlled: np.ndarray  # (K,) bool
    pos_std_m: np.ndarray  # (K,) float64, zeros when exact


class TrackerRows(NamedTuple):
    """The estimator's track snapshot as ``confirmed_tracks`` reads it (K rows, every track)."""

    ids: np.ndarray  # (K,) int64
    pos_m: np.ndarray  # (K, 2)
    vel_m_s: np.ndarray  # (K, 2)
    payload: np.ndarray  # (K,) int64
    gcs_controlled: np.ndarray  # (K,) bool
    cov: np.ndarray  # (K, 4, 4) state covariance, position first
    confirmed: np.ndarray  # (K,) bool


@dataclass(frozen=True)
class TrackArrays:
    """Enemy tracks, one row each (K rows)."""

    ids: np.ndarray  # (K,) int, stable across ticks
    pos_m: np.ndarray  # (K, 2)
    vel_m_s: np.ndarray  # (K, 2)
    payload: np.ndarray  # (K,) 0..3, -1 unknown
    gcs_controlled: np.ndarray  # (K,) bool: seen by an RF sensor (so jamming and hacking work)
    pos_std_m: np.ndarray | None = None  # (K,) RMS position error sqrt(trace P_pos); None: exact

    def __len__(self) -> int:
        return int(self.ids.shape[0])

    @staticmethod
    def empty() -> TrackArrays:
        return TrackArrays(
            ids=np.zeros(0, dtype=np.int64),
            pos_m=np.zeros((0, 2)),
            vel_m_s=np.zeros((0, 2)),
            payload=np.zeros(0, dtype=np.int64),
            gcs_controlled=np.zeros(0, dtype=bool),
        )

    def select(self, mask: np.ndarray) -> TrackArrays:
        return TrackArrays(
            ids=self.ids[mask],
            pos_m=self.pos_m[mask],
            vel_m_s=self.vel_m_s[mask],
            payload=self.payload[mask],
            gcs_controlled=self.gcs_controlled[mask],
            pos_std_m=None if self.pos_std_m is None else self.pos_std_m[mask],
        )

    def std(self) -> np.ndarray:
        """(K,) position error scale (zeros when exact)."""
        return np.zeros(len(self)) if self.pos_std_m is None else self.pos_std_m

    @functools.cached_property
    def rows(self) -> TrackRows:
        """The arrays as the compiled passes read them (made once; a length that is not K is a
        ValueError here, not a read past the end there)."""
        f, k = np.ascontiguousarray, len(self)
        return TrackRows(
            ids=f(self.ids, dtype=np.int64),
            pos_m=f(self.pos_m, dtype=float).reshape(k, 2),
            vel_m_s=f(self.vel_m_s, dtype=float).reshape(k, 2),
            payload=f(self.payload, dtype=np.int64).reshape(k),
            gcs_controlled=f(self.gcs_controlled, dtype=bool).reshape(k),
            pos_std_m=f(self.std(), dtype=float).reshape(k),
        )

    def index_of(self, ids: np.ndarray) -> np.ndarray:
        """Row of each id in ``ids`` (-1 where absent)."""
        ids = np.asarray(ids, dtype=np.int64)
        if len(self) == 0 or ids.size == 0:
            return np.full(ids.shape, -1, dtype=np.int64)
        rows = index_rows(np.ascontiguousarray(self.ids, dtype=np.int64), np.ascontiguousarray(ids.reshape(-1)))
        return rows.reshape(ids.shape)


@kernel("policies.kernels:index_rows")
def index_rows(track_ids: np.ndarray, ids: np.ndarray) -> np.ndarray:
    """The row of each of ``ids`` in ``track_ids``, -1 where absent (a repeated track id: its
    first row): a stable sort of the track ids, then a binary search of each id in them."""
    out = np.full(ids.shape[0], -1, dtype=np.int64)
    if track_ids.shape[0] == 0:
        return out
    order = np.argsort(track_ids, kind="stable")
    sorted_ids = track_ids[order]
    at = np.clip(np.searchsorted(sorted_ids, ids), 0, track_ids.shape[0] - 1)
    hit = sorted_ids[at] == ids
    out[hit] = order[at[hit]]
    return out


@kernel("policies.kernels:confirmed_tracks")
def confirmed_tracks(snapshot: TrackerRows) -> TrackRows:
    """The confirmed rows of a tracker snapshot, with their RMS position error
    ``sqrt(max(P_xx + P_yy, 0))``."""
    keep = snapshot.confirmed
    cov = snapshot.cov[keep]
    return TrackRows(
        ids=snapshot.ids[keep],
        pos_m=snapshot.pos_m[keep],
        vel_m_s=snapshot.vel_m_s[keep],
        payload=snapshot.payload[keep],
        gcs_controlled=snapshot.gcs_controlled[keep],
        pos_std_m=np.sqrt(np.maximum(cov[:, 0, 0] + cov[:, 1, 1], 0.0)),
    )


_SNAPSHOT = ("vel_m_s", "payload", "gcs_controlled", "cov", "confirmed")


def from_tracker(tracks, confirmed_only: bool = True) -> TrackArrays:
    """Adapt the estimator's track view (array attributes) to ``TrackArrays``."""
    if confirmed_only and all(hasattr(tracks, name) for name in _SNAPSHOT) and np.ndim(tracks.cov) == 3:
        # the tracker's snapshot: one pass (``confirmed_tracks``), the values of the code below
        f, k = np.ascontiguousarray, len(tracks.ids)
        rows = confirmed_tracks(
            TrackerRows(
                ids=f(tracks.ids, dtype=np.int64).reshape(k),
                pos_m=f(tracks.pos_m, dtype=float).reshape(k, 2),
                vel_m_s=f(tracks.vel_m_s, dtype=float).reshape(k, 2),
                payload=f(tracks.payload, dtype=np.int64).reshape(k),
                gcs_controlled=f(tracks.gcs_controlled, dtype=bool).reshape(k),
                cov=f(tracks.cov, dtype=float),
                confirmed=f(tracks.confirmed, dtype=bool).reshape(k),
            )
        )
        out = TrackArrays(*rows)
        out.__dict__["rows"] = rows  # its ``rows`` already: contiguous, of their dtypes
        return out
    ids = np.asarray(tracks.ids, dtype=np.int64)
    k = ids.shape[0]
    get = lambda name, default: np.asarray(getattr(tracks, name)) if hasattr(tracks, name) else default  # noqa: E731
    pos = np.asarray(tracks.pos_m, dtype=float).reshape(k, 2)
    vel = np.asarray(get("vel_m_s", np.zeros((k, 2))), dtype=float).reshape(k, 2)
    payload = np.asarray(get("payload", np.full(k, UNKNOWN_PAYLOAD)), dtype=np.int64).reshape(k)
    rf = np.asarray(get("gcs_controlled", np.zeros(k, dtype=bool)), dtype=bool).reshape(k)
    std = None
    if hasattr(tracks, "cov"):
        cov = np.asarray(tracks.cov, dtype=float)
        std = np.sqrt(np.maximum(cov[:, 0, 0] + cov[:, 1, 1], 0.0)) if k else np.zeros(0)
    out = TrackArrays(ids=ids, pos_m=pos, vel_m_s=vel, payload=payload, gcs_controlled=rf, pos_std_m=std)
    if confirmed_only and hasattr(tracks, "confirmed"):
        out = out.select(np.asarray(tracks.confirmed, dtype=bool).reshape(k))
    return out


def from_truth(world) -> TrackArrays:
    """Perfect 'tracks' from a World's truth: ids are enemy indices (an ablation, never the default)."""
    e = world.enemies
    flying = e.functional & (e.launch_tick <= world.tick)
    idx = np.flatnonzero(flying)
    return TrackArrays(
        ids=idx.astype(np.int64),
        pos_m=e.pos_m[idx].copy(),
        vel_m_s=e.vel_m_s[idx].copy(),
        payload=e.payload[idx].astype(np.int64),
        gcs_controlled=e.gcs_controlled[idx].copy(),
    )


class TrendWatch:
    """Each track's distance to the area over the last ``window_s`` seconds: its observed trend."""

    def __init__(self, area_m, window_s: float = 30.0) -> None:
        self.area = np.asarray(area_m, dtype=float)
        self.window_s = window_s
        self.reset()

    def reset(self) -> None:
        self.history: dict[int, deque[tuple[float, float]]] = {}

    def update(self, t_s: float, tracks: TrackArrays) -> np.ndarray:
        """Record the tracks' distances to the area at ``t_s``; (K,) m/s: how fast each one's
        distance fell since its oldest sample kept (0 for a track first seen now). A track's
        samples, oldest first, are ``history[id]`` ((t_s, distance) pairs)."""
        d = np.hypot(tracks.pos_m[:, 0] - self.area[0], tracks.pos_m[:, 1] - self.area[1])
        out = np.zeros(len(tracks))
        ids = tracks.ids.tolist()
        for r, (tid, dist) in enumerate(zip(ids, d.tolist(), strict=True)):
            h = self.history.setdefault(tid, deque())
            h.append((t_s, dist))
            while h[0][0] < t_s - self.window_s - 1e-9:
                h.popleft()
            t0, d0 = h[0]
            out[r] = (d0 - dist) / (t_s - t0) if t_s > t0 else 0.0
        alive = set(ids)
        for tid in [t for t in self.history if t not in alive]:
            del self.history[tid]
        return out
