"""The arrays the tracker's parts hand each other, as named tuples.

Both forms of every kernel (the readable one in its component module, the compiled one in
``estimator/kernels/``) take and return these, so that a kernel has a few named arguments
instead of a dozen positional arrays. numba passes a named tuple of arrays to a compiled
function as one argument, its fields by name; the arrays stay the tracker's (a kernel that
updates a column writes into it).

Covariances of 2-D positions are stored as ``(n, 3)`` rows ``[xx, xy, yy]``. The tracks' own
bookkeeping is one record array (``TRACK_DTYPE``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from sim_vehicles.scans import KIND_CODES, SENSOR_KINDS


class Gaussians(NamedTuple):
    """Positions and their covariances: detections, or targets to gate them against."""

    pos_m: np.ndarray  # (n, 2)
    cov: np.ndarray  # (n, 3) [xx, xy, yy]


class TrackStates(NamedTuple):
    """The tracks' filter states: ``x`` (M, 4) ``[x, y, vx, vy]``, ``P`` (M, 4, 4)."""

    x: np.ndarray
    p: np.ndarray


class SensorCodes(NamedTuple):
    """The sensor kinds' integer codes (``sim_vehicles.scans.KIND_CODES``) that the kernels test."""

    eo: int
    rf: int
    ground_radar: int
    n_kinds: int


SENSOR_CODES = SensorCodes(KIND_CODES["eo"], KIND_CODES["rf"], KIND_CODES["ground_radar"], len(SENSOR_KINDS))


class Detections(NamedTuple):
    """The flat detections of one tick (or of one scan in sequential fusion), row k one detection."""

    pos_m: np.ndarray  # (K, 2)
    sensor_pos_m: np.ndarray  # (K, 2) the position of the sensor that made it
    scan: np.ndarray  # (K,) int64 index of its scan in the tick
    kind: np.ndarray  # (K,) int64 sensor kind code
    payload: np.ndarray  # (K,) int64 EO payload class, -1 none
    src: np.ndarray  # (K,) int64 index in the input (scans in order, detections in order)

    def take(self, idx: np.ndarray) -> Detections:
        """The detections ``idx`` (indices or a mask)."""
        if idx.dtype == bool:
            return Detections(*(a.compress(idx, axis=0) for a in self))
        return Detections(*(a.take(idx, axis=0) for a in self))


def no_detections() -> Detections:
    e = np.zeros(0, dtype=np.int64)
    return Detections(np.zeros((0, 2)), np.zeros((0, 2)), e, e.copy(), e.copy(), e.copy())


class Updates(NamedTuple):
    """Detection ``det[i]`` (a row of the tick's detections) updates track ``track[i]`` (a row of the tracks)."""

    det: np.ndarray  # (n,) int64
    track: np.ndarray  # (n,) int64


N_CLASSES = 4  # payload classes: 0 safe, 1 unknown, 2 moderate, 3 dangerous

TRACK_DTYPE = np.dtype(
    [
        ("ids", np.int64),  # stable, never reused
        ("hist", np.int64),  # bit mask: hit in each of the last N ticks (bit 0 the latest)
        ("age", np.int64),  # ticks since birth
        ("hits", np.int64),  # ticks with at least one detection
        ("confirmed", np.bool_),
        ("t_hit", np.float64),  # time of the last update
        ("logp", np.float64, (N_CLASSES,)),  # payload class log-probabilities
        ("gcs", np.bool_),  # heard by an RF sensor once
        ("hit_now", np.bool_),  # updated this tick
        ("rf_now", np.bool_),  # heard by an RF sensor this tick
        ("rf_miss", np.int64),  # ticks in a row an RF sensor in range did not hear it
        ("onboard", np.bool_),  # its last detections were all by onboard sensors (not ground radar)
        ("gr_miss", np.int64),  # ticks in a row it was inside a ground radar's beam and not detected
    ],
    align=True,
)
"""The tracker's per-track bookkeeping besides the filter state: a record array, one record per
track (``cols["hit_now"]`` in NumPy, ``cols.hit_now`` in a kernel). One array is one argument: a
kernel that reads a few columns does not pay for unboxing every one."""


def join_tracks(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The track records ``a``, then ``b``: their bytes concatenated (numpy's concatenation of
    structured arrays promotes the dtypes field by field, four times slower)."""
    return np.concatenate((a.view(np.uint8), b.view(np.uint8))).view(TRACK_DTYPE)


def new_tracks(ids: np.ndarray, t_s: float, log_prior: np.ndarray) -> np.ndarray:
    """The columns of tracks born now (hit at ``t_s``) with ids ``ids`` and payload ``log_prior``."""
    cols = np.zeros(ids.shape[0], dtype=TRACK_DTYPE)
    cols["ids"] = ids
    cols["t_hit"] = t_s
    cols["logp"] = log_prior
    cols["hit_now"] = True
    return cols
