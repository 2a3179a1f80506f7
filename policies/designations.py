"""Track designations of the operator's orders: a track by its id, the one nearest a point, or on a bearing.

A track is designated by its id, as a number or as ``tracks`` prints it (``7`` or ``T7``), or,
for scripts that cannot know ids in advance, by ``nearest X Y`` (the confirmed track nearest a
point) or ``bearing DEG [TOL]`` (the confirmed track nearest the restricted area within TOL
degrees, default 30, of that bearing seen from the area's centre); ``resolve_track`` turns a
designation into a track id on the tracks of the tick.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

DEFAULT_BEARING_TOL_DEG = 30.0


@dataclass(frozen=True, kw_only=True)
class TrackId:
    """A track by its id."""

    id: int

    def __str__(self) -> str:
        return str(self.id)


@dataclass(frozen=True, kw_only=True)
class NearestTrack:
    """The confirmed track nearest the point (x_m, y_m)."""

    x_m: float
    y_m: float

    def __str__(self) -> str:
        return f"nearest {self.x_m:g} {self.y_m:g}"


@dataclass(frozen=True, kw_only=True)
class BearingTrack:
    """The confirmed track nearest the area within ``tol_deg`` of ``bearing_deg`` seen from its centre."""

    bearing_deg: float
    tol_deg: float = DEFAULT_BEARING_TOL_DEG

    def __str__(self) -> str:
        return f"bearing {self.bearing_deg:g} {self.tol_deg:g}"


TrackRef = TrackId | NearestTrack | BearingTrack


def resolve_track(
    ref: TrackRef,
    track_ids: np.ndarray,
    track_pos_m: np.ndarray,
    *,
    confirmed: np.ndarray | None = None,
    center_m: Sequence[float] = (3000.0, 3000.0),
) -> int | None:
    """The id of the track ``ref`` designates among this tick's tracks, or None if none fits.

    ``TrackId`` must be present (confirmed or not); the other designations consider confirmed
    tracks only. The supervision layer should keep the designation and resolve it again each tick
    while it yields None or its track is gone, so that a script stays right when tracks appear
    late or are re-initiated under a new id.
    """
    ids = np.asarray(track_ids, dtype=np.int64).reshape(-1)
    if isinstance(ref, TrackId):
        return ref.id if (ids == ref.id).any() else None
    pos = np.asarray(track_pos_m, dtype=float).reshape(-1, 2)
    ok = np.ones(ids.shape[0], dtype=bool) if confirmed is None else np.asarray(confirmed, dtype=bool).reshape(-1)
    if isinstance(ref, NearestTrack):
        d = np.hypot(pos[:, 0] - ref.x_m, pos[:, 1] - ref.y_m)
    else:
        rel = pos - np.asarray(center_m, dtype=float)
        bearing = np.degrees(np.arctan2(rel[:, 1], rel[:, 0]))
        off = np.abs((bearing - ref.bearing_deg + 180.0) % 360.0 - 180.0)
        ok = ok & (off <= ref.tol_deg)
        d = np.hypot(rel[:, 0], rel[:, 1])
    if not ok.any():
        return None
    d = np.where(ok, d, np.inf)
    return int(ids[int(np.argmin(d))])
