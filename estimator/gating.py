"""Gating: which detection may come from which target (track or ally), by Mahalanobis distance.

Candidate pairs are found by a sweep along x (targets sorted by x, every detection looks up the
targets in the strip ``|x_d - x_t| <= radius``), then kept when

    d^2 = (z - H x)^T S^-1 (z - H x) <= gate,      S = H P H^T + R

This costs O(K log T + pairs) instead of the O(K T) of a dense distance matrix.
"""

from __future__ import annotations

import numpy as np


def strip_pairs(det_pos_m: np.ndarray, tgt_pos_m: np.ndarray, radius_m: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """All (detection, target) index pairs with ``|dx| <= radius`` and ``|dy| <= radius``.

    ``radius_m`` is one value or one per detection.
    """
    if det_pos_m.shape[0] == 0 or tgt_pos_m.shape[0] == 0:
        e = np.zeros(0, dtype=np.int64)
        return e, e
    order = np.argsort(tgt_pos_m[:, 0], kind="stable")
    xs = tgt_pos_m[order, 0]
    lo = np.searchsorted(xs, det_pos_m[:, 0] - radius_m, "left")
    hi = np.searchsorted(xs, det_pos_m[:, 0] + radius_m, "right")
    counts = hi - lo
    total = int(counts.sum())
    det = np.repeat(np.arange(det_pos_m.shape[0]), counts)
    start = np.cumsum(counts) - counts
    sorted_idx = np.repeat(lo - start, counts) + np.arange(total)
    tgt = order[sorted_idx]
    r = radius_m[det] if np.ndim(radius_m) else radius_m
    keep = np.abs(det_pos_m[det, 1] - tgt_pos_m[tgt, 1]) <= r
    return det[keep], tgt[keep]


TARGET_GROUPS_M2 = np.array([25.0, 400.0])  # bounds of the targets' largest position variance per search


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
    if det_pos_m.shape[0] == 0 or tgt_pos_m.shape[0] == 0:
        e = np.zeros(0, dtype=np.int64)
        return e, e, np.zeros(0), np.zeros(0)
    lam_d = max_eig(det_cov)
    lam_t = max_eig(tgt_cov)
    # targets in groups of similar spread, so that one wide track does not widen every search
    group = np.searchsorted(TARGET_GROUPS_M2, lam_t)
    ds, ts = [], []
    for g in np.unique(group):
        sel = np.flatnonzero(group == g)
        radius = np.sqrt(gate_chi2 * (lam_d + lam_t[sel].max()))
        d, t = strip_pairs(det_pos_m, tgt_pos_m[sel], radius)
        ds.append(d)
        ts.append(sel[t])
    d, t = (np.concatenate(ds), np.concatenate(ts)) if len(ds) > 1 else (ds[0], ts[0])
    y = det_pos_m[d] - tgt_pos_m[t]
    s = det_cov[d] + tgt_cov[t]
    d2, det = mahalanobis2(y, s)
    keep = d2 <= gate_chi2
    return d[keep], t[keep], d2[keep], np.log(det[keep])
