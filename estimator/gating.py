"""Gating: which detection may come from which target (track or ally), by Mahalanobis distance.

Candidate pairs are found through grids of cells over the detections (one per group of similar
spread; every target visits the cells its search box touches), then kept when

    d^2 = (z - H x)^T S^-1 (z - H x) <= gate,      S = H P H^T + R

This costs O(K + T + pairs) instead of the O(K T) of a dense distance matrix; the search and the
test are one compiled loop (``kernels.gate_pairs``).
"""

from __future__ import annotations

import numpy as np

from estimator import kernels


def rows(a: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """``a[idx]`` for a row gather: ``np.take`` is several times faster than fancy indexing of 2-D rows."""
    if idx.dtype == bool:
        return a.compress(idx, axis=0)
    return a.take(idx, axis=0)


def strip_pairs(det_pos_m: np.ndarray, tgt_pos_m: np.ndarray, radius_m: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """All (detection, target) index pairs with ``|dx| <= radius`` and ``|dy| <= radius``.

    ``radius_m`` is one value or one per detection. Detection-major; the targets of one
    detection cell by cell. A compiled grid search (``kernels.strip_pairs``).
    """
    det = np.ascontiguousarray(det_pos_m, dtype=float).reshape(-1, 2)
    r = np.ascontiguousarray(np.broadcast_to(np.asarray(radius_m, dtype=float), (det.shape[0],)))
    return kernels.strip_pairs(det, np.ascontiguousarray(tgt_pos_m, dtype=float).reshape(-1, 2), r)


def max_eig(c: np.ndarray) -> np.ndarray:
    """Largest eigenvalue of ``(n, 3)`` symmetric 2x2 matrices ``[xx, xy, yy]``."""
    return 0.5 * (c[:, 0] + c[:, 2]) + np.hypot(0.5 * (c[:, 0] - c[:, 2]), c[:, 1])


def mahalanobis2(y: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """d^2 of innovations ``y`` (P, 2) under ``s`` (P, 3) ``[xx, xy, yy]``; also det(S)."""
    det = s[:, 0] * s[:, 2] - s[:, 1] * s[:, 1]
    d2 = (y[:, 0] ** 2 * s[:, 2] - 2.0 * y[:, 0] * y[:, 1] * s[:, 1] + y[:, 1] ** 2 * s[:, 0]) / det
    return d2, det


def gate(
    det_pos_m: np.ndarray,
    det_cov: np.ndarray,
    tgt_pos_m: np.ndarray,
    tgt_cov: np.ndarray,
    gate_chi2: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Gated pairs: ``det, tgt, d2, ln det S``. Covariances are ``(n, 3)`` ``[xx, xy, yy]``."""
    f = np.ascontiguousarray
    return kernels.gate_pairs(f(det_pos_m, dtype=float).reshape(-1, 2), f(det_cov, dtype=float).reshape(-1, 3),
                              f(tgt_pos_m, dtype=float).reshape(-1, 2), f(tgt_cov, dtype=float).reshape(-1, 3),
                              float(gate_chi2))
