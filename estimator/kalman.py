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

from estimator.measurement import sym2_inv


def predict(x: np.ndarray, p: np.ndarray, f: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Batched predict; returns new arrays."""
    return x @ f.T, f @ p @ f.T + q


def update(x: np.ndarray, p: np.ndarray, z: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Batched position update. ``z`` (M, 2), ``r`` (M, 3) ``[xx, xy, yy]``.

    Returns ``x, P, innovation y (M, 2), S (M, 3)``.
    """
    s = np.empty_like(r)
    s[:, 0] = p[:, 0, 0] + r[:, 0]
    s[:, 1] = p[:, 0, 1] + r[:, 1]
    s[:, 2] = p[:, 1, 1] + r[:, 2]
    s_inv, _ = sym2_inv(s)
    si = np.empty((r.shape[0], 2, 2))
    si[:, 0, 0] = s_inv[:, 0]
    si[:, 0, 1] = si[:, 1, 0] = s_inv[:, 1]
    si[:, 1, 1] = s_inv[:, 2]
    ph = p[:, :, :2]  # P H^T, (M, 4, 2)
    k = ph @ si  # (M, 4, 2)
    y = z - x[:, :2]
    x_new = x + np.einsum("mij,mj->mi", k, y)
    ikh = np.broadcast_to(np.eye(4), p.shape).copy()
    ikh[:, :, :2] -= k
    rr = np.empty((r.shape[0], 2, 2))
    rr[:, 0, 0] = r[:, 0]
    rr[:, 0, 1] = rr[:, 1, 0] = r[:, 1]
    rr[:, 1, 1] = r[:, 2]
    p_new = ikh @ p @ ikh.transpose(0, 2, 1) + k @ rr @ k.transpose(0, 2, 1)
    p_new = 0.5 * (p_new + p_new.transpose(0, 2, 1))
    return x_new, p_new, y, s


def fuse_measurements(
    track: np.ndarray, z: np.ndarray, r: np.ndarray, n_tracks: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Information-weighted fusion of the detections ``z`` (K, 2), ``r`` (K, 3) of each track.

    ``track`` (K,) names the track of each detection. Returns, for every track index in
    ``0..n_tracks-1``, the fused ``z_f`` (n, 2), ``R_f`` (n, 3) and the detection count (n,);
    rows with no detection are NaN.
    """
    info, _ = sym2_inv(r)
    a = np.bincount(track, info[:, 0], n_tracks)
    b = np.bincount(track, info[:, 1], n_tracks)
    c = np.bincount(track, info[:, 2], n_tracks)
    ex = np.bincount(track, info[:, 0] * z[:, 0] + info[:, 1] * z[:, 1], n_tracks)
    ey = np.bincount(track, info[:, 1] * z[:, 0] + info[:, 2] * z[:, 1], n_tracks)
    count = np.bincount(track, minlength=n_tracks)
    with np.errstate(divide="ignore", invalid="ignore"):
        rf, _ = sym2_inv(np.stack((a, b, c), axis=1))
        zf = np.stack((rf[:, 0] * ex + rf[:, 1] * ey, rf[:, 1] * ex + rf[:, 2] * ey), axis=1)
    return zf, rf, count
