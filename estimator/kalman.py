"""Kalman filter predict and update, batched over all tracks as array operations.

State ``x`` (M, 4) ``[x, y, vx, vy]``, covariance ``P`` (M, 4, 4). The motion model (constant
velocity, ``models.ConstantVelocity``) gives ``F`` and ``Q``; the measurement model
(``measurement``) a position measurement ``z`` (``H = [I 0]``) of covariance ``R``.

Predict (one ``F``, ``Q`` for every track, since all tracks live at the same time):

    x' = F x            P' = F P F^T + Q

Update with a position measurement ``z`` of covariance ``R``:

    y = z - H x         S = H P H^T + R        K = P H^T S^-1
    x' = x + K y        P' = (I - K H) P (I - K H)^T + K R K^T      (Joseph form, as filterpy)

and ``P'`` made exactly symmetric, ``(P' + P'^T) / 2``. Fusing several detections ``z_k, R_k``
of one track at one time: since the position is the only thing observed, the sequential updates
equal one update with the information-weighted mean

    R_f = (sum_k R_k^-1)^-1      z_f = R_f sum_k R_k^-1 z_k

(``fuse_measurements``), which is what the tracker uses to fuse a tick's scans in one step.

Each function is the reference of a compiled kernel (``estimator/kernels/kalman.py``, the same
arithmetic in the same order, row by row), which runs instead unless ``CUAS_KERNELS=0``. The
products are summed term by term (``matmul``) rather than by BLAS, so that both give the same
bits. The kernels take C-contiguous float64 arrays (int64 indices).
"""

from __future__ import annotations

import numpy as np

from sim_vehicles.compiled import kernel


def matmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a @ b`` over the last two axes, each entry ``sum_k a_ik b_kj`` added up from 0 in the
    order of ``k``, as the compiled loops add (BLAS may reorder the sum or fuse a multiply and an
    add, which changes the last bit)."""
    out = np.zeros(())
    for k in range(a.shape[-1]):
        out = out + a[..., :, k, None] * b[..., None, k, :]
    return out


def sym2_inv(c: np.ndarray) -> np.ndarray:
    """Inverses of symmetric 2x2 matrices ``(n, 3)`` ``[xx, xy, yy]``, in the same layout."""
    det = c[:, 0] * c[:, 2] - c[:, 1] * c[:, 1]
    return np.stack((c[:, 2] / det, -c[:, 1] / det, c[:, 0] / det), axis=1)


@kernel("estimator.kernels.kalman:predict")
@np.errstate(all="ignore")  # as the kernel: inf and NaN, no warnings
def predict(x: np.ndarray, p: np.ndarray, f: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Every track predicted with one ``F``, ``Q`` (4, 4): ``x' = F x``, ``P' = F P F^T + Q``; new arrays."""
    return matmul(x, f.T), matmul(matmul(f, p), f.T) + q


@kernel("estimator.kernels.kalman:update")
@np.errstate(all="ignore")  # as the kernel: inf and NaN, no warnings
def update(
    x: np.ndarray, p: np.ndarray, z: np.ndarray, r: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Row n of ``x`` (M, 4), ``p`` (M, 4, 4) updated with the position measurement ``z[n]`` (M, 2)
    of covariance ``r[n]`` (M, 3) ``[xx, xy, yy]``, Joseph form.

    Returns the new ``x``, ``P``, the innovation ``y`` (M, 2) and ``S`` (M, 3).
    """
    s = np.stack((p[:, 0, 0] + r[:, 0], p[:, 0, 1] + r[:, 1], p[:, 1, 1] + r[:, 2]), axis=1)  # H P H^T + R
    s_inv = sym2_inv(s)
    y = z - x[:, :2]
    ph0, ph1 = p[:, :, 0], p[:, :, 1]  # the columns of P H^T
    k0 = ph0 * s_inv[:, None, 0] + ph1 * s_inv[:, None, 1]  # K = P H^T S^-1, column by column
    k1 = ph0 * s_inv[:, None, 1] + ph1 * s_inv[:, None, 2]
    x_new = x + (k0 * y[:, None, 0] + k1 * y[:, None, 1])
    kh = np.zeros_like(p)
    kh[:, :, 0], kh[:, :, 1] = k0, k1  # K H: K in the first two columns (H = [I 0])
    ikh = np.eye(4) - kh
    kr0, kr1 = k0 * r[:, None, 0] + k1 * r[:, None, 1], k0 * r[:, None, 1] + k1 * r[:, None, 2]  # K R
    krk = kr0[:, :, None] * k0[:, None, :] + kr1[:, :, None] * k1[:, None, :]  # K R K^T
    p_new = matmul(matmul(ikh, p), ikh.transpose(0, 2, 1)) + krk
    return x_new, 0.5 * (p_new + p_new.transpose(0, 2, 1)), y, s


@kernel("estimator.kernels.kalman:update_rows")
def update_rows(x: np.ndarray, p: np.ndarray, idx: np.ndarray, z: np.ndarray, r: np.ndarray) -> None:
    """``update`` of the rows ``idx`` (distinct) of ``x`` (M, 4) and ``p`` (M, 4, 4), in place:
    row ``idx[n]`` with measurement ``n``."""
    x[idx], p[idx], _, _ = update(x[idx], p[idx], z, r)


@kernel("estimator.kernels.kalman:fuse_measurements")
@np.errstate(all="ignore")  # as the kernel: inf and NaN, no warnings
def fuse_measurements(
    track: np.ndarray, z: np.ndarray, r: np.ndarray, n_tracks: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Information-weighted fusion of the detections ``z`` (K, 2), ``r`` (K, 3) of each track.

    ``track`` (K,) names the track of each detection. Returns, for every track index in
    ``0..n_tracks-1``, the fused ``z_f`` (n, 2), ``R_f`` (n, 3) and the detection count (n,);
    rows with no detection are NaN. The sums run in input order.
    """
    info = sym2_inv(r)  # R_k^-1
    total = np.stack([np.bincount(track, info[:, c], n_tracks) for c in range(3)], axis=1)  # sum_k R_k^-1
    ex = np.bincount(track, info[:, 0] * z[:, 0] + info[:, 1] * z[:, 1], n_tracks)  # sum_k R_k^-1 z_k
    ey = np.bincount(track, info[:, 1] * z[:, 0] + info[:, 2] * z[:, 1], n_tracks)
    count = np.bincount(track, minlength=n_tracks)
    rf = sym2_inv(total)
    zf = np.stack((rf[:, 0] * ex + rf[:, 1] * ey, rf[:, 1] * ex + rf[:, 2] * ey), axis=1)
    zf[count == 0] = np.nan
    rf[count == 0] = np.nan
    return zf, rf, count
