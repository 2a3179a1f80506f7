"""Gating: which detection may come from which target (track or ally), by Mahalanobis distance.

A detection ``z`` (covariance ``R``) may come from a target at ``H x`` (position covariance
``H P H^T``) when

    d^2 = (z - H x)^T S^-1 (z - H x) <= gate,      S = H P H^T + R

(``d^2`` is chi-square distributed with 2 degrees of freedom for the true target). The readable
forms here test every pair; the compiled kernels (``estimator/kernels/gating.py``) find the
candidate pairs through grids of cells (every target visits the cells its search box touches)
and test only those: O(K + T + pairs) instead of O(K T), the same pairs and values.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from estimator.types import Gaussians
from sim_vehicles.compiled import kernel


class GatedPairs(NamedTuple):
    """The pairs inside the gate: detection ``det[i]`` and target ``tgt[i]``, their ``d^2`` and ``ln det S``."""

    det: np.ndarray  # (P,) int64
    tgt: np.ndarray  # (P,) int64
    d2: np.ndarray  # (P,)
    log_det_s: np.ndarray  # (P,)


def rows(a: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """``a[idx]`` for a row gather: ``np.take`` is several times faster than fancy indexing of 2-D rows."""
    if idx.dtype == bool:
        return a.compress(idx, axis=0)
    return a.take(idx, axis=0)


def max_eig(c: np.ndarray) -> np.ndarray:
    """Largest eigenvalue of ``(n, 3)`` symmetric 2x2 matrices ``[xx, xy, yy]``:
    ``(a + c)/2 + hypot((a - c)/2, b)``."""
    return 0.5 * (c[:, 0] + c[:, 2]) + np.hypot(0.5 * (c[:, 0] - c[:, 2]), c[:, 1])


def pos_cov(p: np.ndarray) -> np.ndarray:
    """The position blocks of state covariances (M, 4, 4) as ``(M, 3)`` rows ``[xx, xy, yy]``."""
    return np.stack((p[:, 0, 0], p[:, 0, 1], p[:, 1, 1]), axis=1)


def mahalanobis2(y: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``d^2 = y^T S^-1 y`` of innovations ``y`` (P, 2) under ``s`` (P, 3) ``[xx, xy, yy]``; also ``det S``."""
    det = s[:, 0] * s[:, 2] - s[:, 1] * s[:, 1]
    d2 = (y[:, 0] ** 2 * s[:, 2] - 2.0 * y[:, 0] * y[:, 1] * s[:, 1] + y[:, 1] ** 2 * s[:, 0]) / det
    return d2, det


@kernel("estimator.kernels.gating:strip_pairs")
@np.errstate(all="ignore")  # as the kernel: inf and NaN, no warnings
def strip_pairs(det_pos_m: np.ndarray, tgt_pos_m: np.ndarray, radius_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """All (detection, target) index pairs with ``|dx| <= radius_m[i]`` and ``|dy| <= radius_m[i]``
    (one radius per detection; non-finite targets pair with nothing).

    Detection-major; within one detection the targets in index order here, cell by cell in the
    compiled kernel (the same pairs).
    """
    r = radius_m[:, None]
    near = np.abs(det_pos_m[:, None, 0] - tgt_pos_m[None, :, 0]) <= r
    near &= np.abs(det_pos_m[:, None, 1] - tgt_pos_m[None, :, 1]) <= r
    near &= np.isfinite(tgt_pos_m).all(axis=1)[None, :]
    det, tgt = np.nonzero(near)
    return det.astype(np.int64), tgt.astype(np.int64)


@kernel("estimator.kernels.gating:gate")
@np.errstate(all="ignore")  # as the kernel: inf and NaN, no warnings
def gate(dets: Gaussians, targets: Gaussians, gate_chi2: float) -> GatedPairs:
    """The (detection, target) pairs inside the gate ``d^2 <= gate_chi2``, ``S = R + P``;
    detection-major, each detection's targets in index order. A detection or target with a
    non-finite position gates nothing."""
    k, t = dets.pos_m.shape[0], targets.pos_m.shape[0]
    y = (dets.pos_m[:, None, :] - targets.pos_m[None, :, :]).reshape(k * t, 2)  # z - H x of every pair
    s = (dets.cov[:, None, :] + targets.cov[None, :, :]).reshape(k * t, 3)  # S = R + H P H^T
    d2, det_s = mahalanobis2(y, s)
    finite = np.isfinite(dets.pos_m).all(axis=1)[:, None] & np.isfinite(targets.pos_m).all(axis=1)[None, :]
    inside = np.flatnonzero((d2 <= gate_chi2) & finite.reshape(k * t))
    return GatedPairs(inside // max(t, 1), inside % max(t, 1), d2[inside], np.log(det_s[inside]))
