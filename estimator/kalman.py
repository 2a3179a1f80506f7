"""Kalman filter predict and update, batched over all tracks as array operations.

State ``x`` (M, 4) ``[x, y, vx, vy]``, covariance ``P`` (M, 4, 4).

Predict (one ``F``, ``Q`` for every track, since all tracks live at the same time):

    x <- F x            P <- F P F^T + Q

Update with a position measurement ``z`` of covariance ``R`` (``H = [I 0]``):

    y = z - H x         S = H P H^T + R        K = P H^T S^-1
    x <- x + K y        P <- (I - K H) P (I - K H)^T + K R K^T      (Joseph form, as filterpy)

Fusing several detections ``z_k, R_k`` of one track at one time: since the position is the only
thing observed, the sequential updates equal one update with the information-weighted mean

    R_f = (sum_k R_k^-1)^-1      z_f = R_f sum_k R_k^-1 z_k

(``fuse_measurements``), which is what the tracker uses to fuse a tick's scans in one step.
"""

from __future__ import annotations

import numpy as np

from estimator import kernels


def predict(x: np.ndarray, p: np.ndarray, f: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Batched predict; returns new arrays."""
    c = np.ascontiguousarray
    return kernels.kf_predict(c(x, dtype=float).reshape(-1, 4), c(p, dtype=float).reshape(-1, 4, 4), c(f, dtype=float),
                              c(q, dtype=float))


def update(x: np.ndarray, p: np.ndarray, z: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Batched position update. ``z`` (M, 2), ``r`` (M, 3) ``[xx, xy, yy]``.

    Returns ``x, P, innovation y (M, 2), S (M, 3)``.
    """
    f = np.ascontiguousarray
    return kernels.kf_update(f(x, dtype=float).reshape(-1, 4), f(p, dtype=float).reshape(-1, 4, 4),
                             f(z, dtype=float).reshape(-1, 2), f(r, dtype=float).reshape(-1, 3))


def update_rows(x: np.ndarray, p: np.ndarray, idx: np.ndarray, z: np.ndarray, r: np.ndarray) -> None:
    """``update`` of the rows ``idx`` of ``x`` (M, 4) and ``p`` (M, 4, 4), in place."""
    c = np.ascontiguousarray
    if x.flags.c_contiguous and p.flags.c_contiguous and x.dtype == np.float64 and p.dtype == np.float64:
        kernels.kf_update_rows(x, p, c(idx, dtype=np.int64), c(z, dtype=float).reshape(-1, 2),
                               c(r, dtype=float).reshape(-1, 3))
    else:
        x[idx], p[idx], _, _ = update(x[idx], p[idx], z, r)


def fuse_measurements(
    track: np.ndarray, z: np.ndarray, r: np.ndarray, n_tracks: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Information-weighted fusion of the detections ``z`` (K, 2), ``r`` (K, 3) of each track.

    ``track`` (K,) names the track of each detection. Returns, for every track index in
    ``0..n_tracks-1``, the fused ``z_f`` (n, 2), ``R_f`` (n, 3) and the detection count (n,);
    rows with no detection are NaN.
    """
    return kernels.fuse(np.ascontiguousarray(track, dtype=np.int64), np.ascontiguousarray(z, dtype=float).reshape(-1, 2),
                        np.ascontiguousarray(r, dtype=float).reshape(-1, 3), int(n_tracks))
