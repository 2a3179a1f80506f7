"""Compiled ``estimator.gating``: the pair search on a grid of cells and the Mahalanobis gate.

There are many more detections than targets: ``gate`` buckets the detections in grids of cells,
one grid per group of similar spread (``DET_GROUP_BOUNDS_M2``, so that one coarse detection does
not widen every box; the grids share one counting sort), and each target visits the cells of its
box in each group: ``d^2 <= gate`` bounds ``|y_x|`` by ``sqrt(gate * S_xx)`` and ``|y_y|`` by
``sqrt(gate * S_yy)``, ``S_xx <= P_xx + max R_xx`` of the group. This costs O(K + T + pairs)
instead of the O(K T) of the readable form's dense distance matrix; the pairs and their values
are the same.
"""

from __future__ import annotations

import math

import numpy as np

from estimator.gating import GatedPairs
from estimator.kernels.base import I64, grid, grow, jit, mahalanobis2, span


@jit
def strip_pairs(det, tgt, radius):
    """``gating.strip_pairs``: pairs ``(i, k)`` with ``|det_i - tgt_k| <= radius_i`` in x and in
    y, found through a grid of cells over the targets; detection-major, the targets of one
    detection cell by cell (not in index order)."""
    n_d, n_t = det.shape[0], tgt.shape[0]
    out_d = np.empty(max(16, 4 * n_d), dtype=I64)
    out_t = np.empty_like(out_d)
    n = 0
    if n_d == 0 or n_t == 0:
        return out_d[:0], out_t[:0]
    order, start, x0, y0, inv, ncx, ncy = grid(tgt, 2.0 * radius.mean())
    for i in range(n_d):
        xd, yd, r = det[i, 0], det[i, 1], radius[i]
        cx0, cx1 = span(xd, r, x0, inv, ncx)
        cy0, cy1 = span(yd, r, y0, inv, ncy)
        for cy in range(cy0, cy1 + 1):
            for c in range(cy * ncx + cx0, cy * ncx + cx1 + 1):
                for j in range(start[c], start[c + 1]):
                    k = order[j]
                    if abs(xd - tgt[k, 0]) <= r and abs(yd - tgt[k, 1]) <= r:
                        if n == out_d.shape[0]:
                            out_d, out_t = grow(out_d, n), grow(out_t, n)
                        out_d[n], out_t[n] = i, k
                        n += 1
    return out_d[:n], out_t[:n]


DET_GROUP_BOUNDS_M2 = (25.0, 100.0, 400.0)  # detections are bucketed in groups of similar spread (larger axis variance)


@jit
def _gate_arrays(det, det_cov, tgt, tgt_cov, gate_chi2):
    """``gate`` on plain arrays: ``det, tgt, d2, ln det S``. A detection or target with a
    non-finite position gates nothing (its ``d^2`` would be NaN)."""
    n_d, n_t = det.shape[0], tgt.shape[0]
    e = np.zeros(0, dtype=I64)
    if n_d == 0 or n_t == 0:
        return e, e.copy(), np.zeros(0), np.zeros(0)
    ng = len(DET_GROUP_BOUNDS_M2) + 1
    group = np.full(n_d, -1, dtype=I64)
    count = np.zeros(ng, dtype=I64)
    rxx = np.zeros(ng)
    ryy = np.zeros(ng)
    x0 = y0 = np.inf
    x1 = y1 = -np.inf
    for i in range(n_d):
        x, y = det[i, 0], det[i, 1]
        if not (math.isfinite(x) and math.isfinite(y)):
            continue
        x0, x1, y0, y1 = min(x0, x), max(x1, x), min(y0, y), max(y1, y)
        v = max(det_cov[i, 0], det_cov[i, 2])
        g = 0
        while g < ng - 1 and not v <= DET_GROUP_BOUNDS_M2[g]:
            g += 1
        group[i] = g
        count[g] += 1
        rxx[g] = max(rxx[g], det_cov[i, 0])
        ryy[g] = max(ryy[g], det_cov[i, 2])
    if not x0 <= x1:  # no finite detection
        return e, e.copy(), np.zeros(0), np.zeros(0)
    p_typ = 0.0  # the targets' mean spread sizes the cells
    for k in range(n_t):
        v = max(tgt_cov[k, 0], tgt_cov[k, 2])
        if math.isfinite(v):
            p_typ += v / n_t
    # one grid per group (cells about the size of a typical box, at most 16 n + 64 of them), all
    # cells numbered in one range: group g's cell (cx, cy) is base[g] + cy * ncx[g] + cx
    inv = np.ones(ng)
    ncx = np.ones(ng, dtype=I64)
    ncy = np.ones(ng, dtype=I64)
    base = np.zeros(ng + 1, dtype=I64)
    for g in range(ng):
        if count[g]:
            cell = 2.0 * math.sqrt(gate_chi2 * (p_typ + max(rxx[g], ryy[g])))
            if not (cell > 0 and math.isfinite(cell)):
                cell = max(x1 - x0, y1 - y0, 1.0)
            while True:
                ncx[g], ncy[g] = int((x1 - x0) / cell) + 1, int((y1 - y0) / cell) + 1
                if ncx[g] * ncy[g] <= 16 * count[g] + 64:
                    break
                cell *= 1.5
            inv[g] = 1.0 / cell
        base[g + 1] = base[g] + ncx[g] * ncy[g]
    cell_of = np.empty(n_d, dtype=I64)
    start = np.zeros(base[ng] + 1, dtype=I64)
    for i in range(n_d):
        g = group[i]
        if g >= 0:
            c = (
                base[g]
                + min(int((det[i, 1] - y0) * inv[g]), ncy[g] - 1) * ncx[g]
                + min(int((det[i, 0] - x0) * inv[g]), ncx[g] - 1)
            )
            cell_of[i] = c
            start[c + 1] += 1
    for c in range(base[ng]):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    order = np.empty(start[base[ng]], dtype=I64)
    for i in range(n_d):
        if group[i] >= 0:
            order[fill[cell_of[i]]] = i
            fill[cell_of[i]] += 1
    # the detections' positions and covariances in cell order: the search reads them in sequence
    sd = np.empty((order.shape[0], 5))
    for j in range(order.shape[0]):
        i = order[j]
        sd[j, 0], sd[j, 1] = det[i, 0], det[i, 1]
        sd[j, 2], sd[j, 3], sd[j, 4] = det_cov[i, 0], det_cov[i, 1], det_cov[i, 2]
    cap = 4 * n_d + 64
    out_d, out_t, out_d2, out_ld = np.empty(cap, dtype=I64), np.empty(cap, dtype=I64), np.empty(cap), np.empty(cap)
    n = 0
    for g in range(ng):
        if count[g] == 0:
            continue
        nx, ny, ig, b0 = ncx[g], ncy[g], inv[g], base[g]
        for k in range(n_t):
            xt, yt = tgt[k, 0], tgt[k, 1]
            if not (math.isfinite(xt) and math.isfinite(yt)):
                continue
            p0, p1, p2 = tgt_cov[k, 0], tgt_cov[k, 1], tgt_cov[k, 2]
            cx0, cx1 = span(xt, math.sqrt(gate_chi2 * (p0 + rxx[g])), x0, ig, nx)
            cy0, cy1 = span(yt, math.sqrt(gate_chi2 * (p2 + ryy[g])), y0, ig, ny)
            if cx1 < cx0:
                continue
            for cy in range(cy0, cy1 + 1):
                # the cells cx0..cx1 of a row are contiguous in ``order``
                lo, hi = start[b0 + cy * nx + cx0], start[b0 + cy * nx + cx1 + 1]
                if n + hi - lo > out_d.shape[0]:
                    out_d, out_t = grow(out_d, n + hi - lo), grow(out_t, n + hi - lo)
                    out_d2, out_ld = grow(out_d2, n + hi - lo), grow(out_ld, n + hi - lo)
                for j in range(lo, hi):
                    a, b = sd[j, 0] - xt, sd[j, 1] - yt
                    s0, s1, s2 = sd[j, 2] + p0, sd[j, 3] + p1, sd[j, 4] + p2
                    dt = s0 * s2 - s1 * s1
                    d2 = mahalanobis2(a, b, s0, s1, s2, dt)
                    # written whatever the test says, kept when it passes (no branch to mispredict);
                    # the logarithms come later, for the kept pairs only
                    out_d[n] = j
                    out_t[n] = k
                    out_d2[n] = d2
                    out_ld[n] = dt
                    n += d2 <= gate_chi2
    # detection-major (a detection is in one group, its pairs in target order): a counting sort
    first = np.zeros(n_d + 1, dtype=I64)
    for q in range(n):
        out_d[q] = order[out_d[q]]
        first[out_d[q] + 1] += 1
    for i in range(n_d):
        first[i + 1] += first[i]
    d, t, d2s, ld = np.empty(n, dtype=I64), np.empty(n, dtype=I64), np.empty(n), np.empty(n)
    for q in range(n):
        r = first[out_d[q]]
        first[out_d[q]] += 1
        d[r], t[r], d2s[r], ld[r] = out_d[q], out_t[q], out_d2[q], math.log(out_ld[q])
    return d, t, d2s, ld


@jit
def gate(dets, targets, gate_chi2):
    """``gating.gate``: the pairs with ``d^2 = y^T S^-1 y <= gate_chi2`` (``y = z - x``,
    ``S = R + P``), detection-major, each detection's targets in index order."""
    d, t, d2, log_det = _gate_arrays(dets.pos_m, dets.cov, targets.pos_m, targets.cov, gate_chi2)
    return GatedPairs(d, t, d2, log_det)
