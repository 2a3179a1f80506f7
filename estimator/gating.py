"""Gating: which detection may come from which target (track or ally), by Mahalanobis distance.

Candidate pairs are found by a sweep along x (targets sorted by x, every detection looks up the
targets in the strip ``|x_d - x_t| <= radius``), then kept when

    d^2 = (z - H x)^T S^-1 (z - H x) <= gate,      S = H P H^T + R

This costs O(K log T + pairs) instead of the O(K T) of a dense distance matrix.
"""

from __future__ import annotations

import numpy as np


def rows(a: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """``a[idx]`` for a row gather: ``np.take`` is several times faster than fancy indexing of 2-D rows."""
    if idx.dtype == bool:
        return a.compress(idx, axis=0)
    return a.take(idx, axis=0)


def strip_pairs(det_pos_m: np.ndarray, tgt_pos_m: np.ndarray, radius_m: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """All (detection, target) index pairs with ``|dx| <= radius`` and ``|dy| <= radius``.

    ``radius_m`` is one value or one per detection. Targets are sorted by x and cut into bins
    of a regular x grid; each detection finds the targets of its strip through the bin table by
    arithmetic (no binary search per detection), then the pairs are checked exactly.
    """
    n_det, n_tgt = det_pos_m.shape[0], tgt_pos_m.shape[0]
    if n_det == 0 or n_tgt == 0:
        e = np.zeros(0, dtype=np.int64)
        return e, e
    r = np.broadcast_to(np.asarray(radius_m, dtype=float), (n_det,))
    order = np.argsort(tgt_pos_m[:, 0], kind="stable")
    xs = tgt_pos_m[:, 0].take(order)
    x0, span = float(xs[0]), float(xs[-1] - xs[0])
    n_bins = int(min(max(span / max(float(r.min()), 1e-6), 1.0), 4 * n_tgt + 16))
    width = span / n_bins if span > 0 else 1.0
    # edges[b]: first target (in x order) with x >= x0 + b * width; bins 0..n_bins, n_bins + 1 = end
    edges = np.searchsorted(xs, x0 + width * np.arange(n_bins + 2), "left")
    edges[-1] = n_tgt
    xd = det_pos_m[:, 0]
    inv_w = 1.0 / width
    # clip to [0, n_bins + 1] first, then truncation is the floor (float // is much slower)
    lo_bin = np.clip((xd - r - x0) * inv_w, 0, n_bins + 1).astype(np.int64)
    hi_bin = np.clip((xd + r - x0) * inv_w + 1.0, 0, n_bins + 1).astype(np.int64)
    lo, hi = edges.take(lo_bin), edges.take(hi_bin)
    counts = hi - lo
    total = int(counts.sum())
    if total == 0:
        e = np.zeros(0, dtype=np.int64)
        return e, e
    det = np.repeat(np.arange(n_det), counts)
    start = np.cumsum(counts) - counts
    tgt = np.take(order, np.repeat(lo - start, counts) + np.arange(total))
    rr = r.take(det)
    keep = np.abs(xd.take(det) - tgt_pos_m[:, 0].take(tgt)) <= rr
    keep &= np.abs(det_pos_m[:, 1].take(det) - tgt_pos_m[:, 1].take(tgt)) <= rr
    return det[keep], tgt[keep]


DENSE_TARGETS = 8  # a group this small is searched by a dense comparison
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
    for g in np.flatnonzero(np.bincount(group)):
        sel = np.flatnonzero(group == g)
        radius = np.sqrt(gate_chi2 * (lam_d + lam_t[sel].max()))
        if sel.size <= DENSE_TARGETS:
            tp = tgt_pos_m.take(sel, axis=0)
            r = radius[:, None]
            near = np.abs(det_pos_m[:, 0:1] - tp[:, 0]) <= r
            near &= np.abs(det_pos_m[:, 1:2] - tp[:, 1]) <= r
            d, t = np.nonzero(near)
        else:
            d, t = strip_pairs(det_pos_m, tgt_pos_m[sel], radius)
        ds.append(d)
        ts.append(sel[t])
    d, t = (np.concatenate(ds), np.concatenate(ts)) if len(ds) > 1 else (ds[0], ts[0])
    y = rows(det_pos_m, d) - rows(tgt_pos_m, t)
    s = rows(det_cov, d) + rows(tgt_cov, t)
    d2, det = mahalanobis2(y, s)
    keep = d2 <= gate_chi2
    return d[keep], t[keep], d2[keep], np.log(det[keep])
