"""Compiled loops of the tracker's hot paths (numba, compiled once and cached on disk).

A tick of the ``overloaded`` scenario brings ~2,500 detections for ~150 tracks and 50 allies;
done as numpy array operations, each of the tracker's steps is a few dozen calls on small
arrays, and the per-call overhead, not the arithmetic, is the cost. These loops do the same
arithmetic in the same order (no ``fastmath``: no reassociation, no fused multiply-add), so
they give the same numbers as the array code they replace, and numpy's error model (a division
by zero gives inf or NaN, never an exception).

Search and gating (``strip_pairs``: the targets bucketed in a regular grid of cells, each
detection visiting the cells its box touches; ``gate_pairs``: the other way round, as there are
many more detections than targets), association (``split_pairs``, ``drop_friendly``,
``pairs_without``, ``on_tracks``, ``presolve``, ``rest_problem``, ``lsap``: scipy's
``linear_sum_assignment`` algorithm, ``assign_pairs``: all of it in one call), filtering
(``fuse``, ``fuse_at``, ``fused_updates``, ``weak_split``, ``kf_predict``, ``kf_update``,
``kf_update_rows``, ``mark_updated``), the passes (``first_pass_targets``, ``rescue_pairs``),
births (``birth_clusters``), and the rest of a tick (``flatten``, ``detection_cov``,
``classify``, ``payload_of``, ``reported_confirmed``, ``ground_radar_beams``, ``in_beam``,
``life_cycle``, ``duplicates``). ``compile_all`` compiles them all.

The first call in a fresh environment compiles (20-40 s for all of them) and writes the machine
code beside this file (``__pycache__``, or numba's user cache where that is read-only); later
processes load it in about half a second.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_I64 = np.int64
# numpy's error model: a division by zero gives inf/NaN as in the array code, never an exception
_jit = njit(cache=True, error_model="numpy")


@_jit
def _grow(a, n):
    out = np.empty(max(2 * a.shape[0], n + 16), dtype=a.dtype)
    out[: a.shape[0]] = a
    return out


@_jit
def _grid(tgt, cell):
    """Targets bucketed in a regular grid of square cells (side ``cell``, grown so that there
    are at most ``16 n + 64`` cells): ``order`` lists the targets cell by cell (row-major, each
    cell's targets in index order), ``start[c]:start[c + 1]`` is cell ``c``'s slice. Non-finite
    targets are left out. Returns ``order, start, x0, y0, 1 / cell, ncx, ncy``."""
    n = tgt.shape[0]
    x0 = y0 = np.inf
    x1 = y1 = -np.inf
    for k in range(n):
        x, y = tgt[k, 0], tgt[k, 1]
        if math.isfinite(x) and math.isfinite(y):
            x0, x1, y0, y1 = min(x0, x), max(x1, x), min(y0, y), max(y1, y)
    if not x0 <= x1:  # no finite target
        return np.zeros(0, dtype=_I64), np.zeros(2, dtype=_I64), 0.0, 0.0, 1.0, 1, 1
    if not (cell > 0 and math.isfinite(cell)):
        cell = max(x1 - x0, y1 - y0, 1.0)
    limit = 16 * n + 64
    while True:
        ncx, ncy = int((x1 - x0) / cell) + 1, int((y1 - y0) / cell) + 1
        if ncx * ncy <= limit:
            break
        cell *= 1.5
    inv = 1.0 / cell
    cell_of = np.full(n, -1, dtype=_I64)
    start = np.zeros(ncx * ncy + 1, dtype=_I64)
    for k in range(n):
        x, y = tgt[k, 0], tgt[k, 1]
        if math.isfinite(x) and math.isfinite(y):
            c = min(int((y - y0) * inv), ncy - 1) * ncx + min(int((x - x0) * inv), ncx - 1)
            cell_of[k] = c
            start[c + 1] += 1
    for c in range(ncx * ncy):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    order = np.empty(start[ncx * ncy], dtype=_I64)
    for k in range(n):
        c = cell_of[k]
        if c >= 0:
            order[fill[c]] = k
            fill[c] += 1
    return order, start, x0, y0, inv, ncx, ncy


@_jit
def _span(v, r, v0, inv, nc):
    """The cells ``lo..hi`` (inclusive, clipped) that ``[v - r, v + r]`` touches; ``lo > hi``
    for none. A margin keeps rounding from dropping a cell on the boundary."""
    if not math.isfinite(r):
        return 0, nc - 1
    m = r * (1.0 + 1e-9) + 1e-9
    a, b = (v - m - v0) * inv, (v + m - v0) * inv
    if not (b >= 0 and a < nc):
        return 1, 0
    return (0 if a < 0 else int(a)), (nc - 1 if b >= nc - 1 else int(b))


@_jit
def strip_pairs(det, tgt, radius):
    """Pairs ``(i, k)`` with ``|det_i - tgt_k| <= radius_i`` in x and in y; detection-major,
    the targets of one detection cell by cell."""
    n_d, n_t = det.shape[0], tgt.shape[0]
    out_d = np.empty(max(16, 4 * n_d), dtype=_I64)
    out_t = np.empty_like(out_d)
    n = 0
    if n_d == 0 or n_t == 0:
        return out_d[:0], out_t[:0]
    order, start, x0, y0, inv, ncx, ncy = _grid(tgt, 2.0 * radius.mean())
    for i in range(n_d):
        xd, yd, r = det[i, 0], det[i, 1], radius[i]
        cx0, cx1 = _span(xd, r, x0, inv, ncx)
        cy0, cy1 = _span(yd, r, y0, inv, ncy)
        for cy in range(cy0, cy1 + 1):
            for c in range(cy * ncx + cx0, cy * ncx + cx1 + 1):
                for j in range(start[c], start[c + 1]):
                    k = order[j]
                    if abs(xd - tgt[k, 0]) <= r and abs(yd - tgt[k, 1]) <= r:
                        if n == out_d.shape[0]:
                            out_d, out_t = _grow(out_d, n), _grow(out_t, n)
                        out_d[n], out_t[n] = i, k
                        n += 1
    return out_d[:n], out_t[:n]


@_jit
def _mahalanobis2(a, b, s0, s1, s2, det):
    """``y^T S^-1 y`` of ``y = (a, b)``, ``S = [[s0, s1], [s1, s2]]`` of determinant ``det``
    (the expression of ``gating.mahalanobis2``, term for term)."""
    return (a**2 * s2 - 2.0 * a * b * s1 + b**2 * s0) / det


@_jit
def _eig(a, b, c):
    """Largest eigenvalue of ``[[a, b], [b, c]]`` (``gating.max_eig``, with ``hypot``)."""
    return 0.5 * (a + c) + math.hypot(0.5 * (a - c), b)


@_jit
def _pos_var(p, i):
    """Largest eigenvalue of the position block of ``p[i]``."""
    return _eig(p[i, 0, 0], p[i, 0, 1], p[i, 1, 1])


DET_GROUP_BOUNDS_M2 = (25.0, 100.0, 400.0)  # detections are bucketed in groups of similar spread (larger axis variance)


@_jit
def gate_pairs(det, det_cov, tgt, tgt_cov, gate_chi2):
    """Pairs with ``d^2 = y^T S^-1 y <= gate_chi2`` (``y = z - x``, ``S = R + P``); returns
    ``det, tgt, d2, ln det S``, detection-major, each detection's targets in index order.
    Covariances are ``(n, 3)`` ``[xx, xy, yy]``.

    There are many more detections than targets: the detections are bucketed in grids of
    cells, one grid per group of similar spread (``DET_GROUP_BOUNDS_M2``, so that one coarse
    detection does not widen every box; the grids share one counting sort), and each target
    visits the cells of its box in each group: ``d^2 <= gate`` bounds ``|y_x|`` by
    ``sqrt(gate * S_xx)`` and ``|y_y|`` by ``sqrt(gate * S_yy)``, ``S_xx <= P_xx + max R_xx``
    of the group. A detection or target with a non-finite position gates nothing (its ``d^2``
    would be NaN)."""
    n_d, n_t = det.shape[0], tgt.shape[0]
    e = np.zeros(0, dtype=_I64)
    if n_d == 0 or n_t == 0:
        return e, e.copy(), np.zeros(0), np.zeros(0)
    ng = len(DET_GROUP_BOUNDS_M2) + 1
    group = np.full(n_d, -1, dtype=_I64)
    count = np.zeros(ng, dtype=_I64)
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
    ncx = np.ones(ng, dtype=_I64)
    ncy = np.ones(ng, dtype=_I64)
    base = np.zeros(ng + 1, dtype=_I64)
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
    cell_of = np.empty(n_d, dtype=_I64)
    start = np.zeros(base[ng] + 1, dtype=_I64)
    for i in range(n_d):
        g = group[i]
        if g >= 0:
            c = (base[g] + min(int((det[i, 1] - y0) * inv[g]), ncy[g] - 1) * ncx[g]
                 + min(int((det[i, 0] - x0) * inv[g]), ncx[g] - 1))
            cell_of[i] = c
            start[c + 1] += 1
    for c in range(base[ng]):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    order = np.empty(start[base[ng]], dtype=_I64)
    for i in range(n_d):
        if group[i] >= 0:
            order[fill[cell_of[i]]] = i
            fill[cell_of[i]] += 1
    # the detections' positions and covariances in cell order: the search reads them in sequence
    sd = np.empty((order.shape[0], 5))
    for j in range(order.shape[0]):
        i = order[j]
        sd[j, 0], sd[j, 1], sd[j, 2], sd[j, 3], sd[j, 4] = det[i, 0], det[i, 1], det_cov[i, 0], det_cov[i, 1], det_cov[i, 2]
    cap = 4 * n_d + 64
    out_d, out_t, out_d2, out_ld = np.empty(cap, dtype=_I64), np.empty(cap, dtype=_I64), np.empty(cap), np.empty(cap)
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
            cx0, cx1 = _span(xt, math.sqrt(gate_chi2 * (p0 + rxx[g])), x0, ig, nx)
            cy0, cy1 = _span(yt, math.sqrt(gate_chi2 * (p2 + ryy[g])), y0, ig, ny)
            if cx1 < cx0:
                continue
            for cy in range(cy0, cy1 + 1):
                # the cells cx0..cx1 of a row are contiguous in ``order``
                lo, hi = start[b0 + cy * nx + cx0], start[b0 + cy * nx + cx1 + 1]
                if n + hi - lo > out_d.shape[0]:
                    out_d, out_t = _grow(out_d, n + hi - lo), _grow(out_t, n + hi - lo)
                    out_d2, out_ld = _grow(out_d2, n + hi - lo), _grow(out_ld, n + hi - lo)
                for j in range(lo, hi):
                    a, b = sd[j, 0] - xt, sd[j, 1] - yt
                    s0, s1, s2 = sd[j, 2] + p0, sd[j, 3] + p1, sd[j, 4] + p2
                    dt = s0 * s2 - s1 * s1
                    d2 = _mahalanobis2(a, b, s0, s1, s2, dt)
                    # written whatever the test says, kept when it passes (no branch to mispredict);
                    # the logarithms come later, for the kept pairs only
                    out_d[n] = j
                    out_t[n] = k
                    out_d2[n] = d2
                    out_ld[n] = dt
                    n += d2 <= gate_chi2
    # detection-major (a detection is in one group, its pairs in target order): a counting sort
    first = np.zeros(n_d + 1, dtype=_I64)
    for q in range(n):
        out_d[q] = order[out_d[q]]
        first[out_d[q] + 1] += 1
    for i in range(n_d):
        first[i + 1] += first[i]
    d, t, d2s, ld = np.empty(n, dtype=_I64), np.empty(n, dtype=_I64), np.empty(n), np.empty(n)
    for q in range(n):
        r = first[out_d[q]]
        first[out_d[q]] += 1
        d[r], t[r], d2s[r], ld[r] = out_d[q], out_t[q], out_d2[q], math.log(out_ld[q])
    return d, t, d2s, ld


@_jit
def fuse(track, z, r, n_tracks):
    """Information-weighted fusion per track: ``z_f`` (n, 2), ``R_f`` (n, 3), count (n,); NaN
    rows for tracks without a detection. Sums in input order, as ``np.bincount``."""
    return fuse_at(track, np.arange(track.shape[0]), z, r, n_tracks)


@_jit
def fuse_at(track, idx, z, r, n_tracks):
    """``fuse`` of the detections ``idx`` (rows of ``z``, ``r``) into their tracks ``track``."""
    acc = np.zeros((n_tracks, 5))
    count = np.zeros(n_tracks, dtype=_I64)
    for i in range(track.shape[0]):
        m, q = track[i], idx[i]
        a, b, c = r[q, 0], r[q, 1], r[q, 2]
        det = a * c - b * b
        ia, ib, ic = c / det, -b / det, a / det
        acc[m, 0] += ia
        acc[m, 1] += ib
        acc[m, 2] += ic
        acc[m, 3] += ia * z[q, 0] + ib * z[q, 1]
        acc[m, 4] += ib * z[q, 0] + ic * z[q, 1]
        count[m] += 1
    zf = np.empty((n_tracks, 2))
    rf = np.empty((n_tracks, 3))
    for m in range(n_tracks):
        if count[m] == 0:
            zf[m, 0] = zf[m, 1] = np.nan
            rf[m, 0] = rf[m, 1] = rf[m, 2] = np.nan
            continue
        a, b, c = acc[m, 0], acc[m, 1], acc[m, 2]
        det = a * c - b * b
        f0, f1, f2 = c / det, -b / det, a / det
        rf[m, 0], rf[m, 1], rf[m, 2] = f0, f1, f2
        zf[m, 0] = f0 * acc[m, 3] + f1 * acc[m, 4]
        zf[m, 1] = f1 * acc[m, 3] + f2 * acc[m, 4]
    return zf, rf, count


@_jit
def fused_updates(track, idx, z, r, n_tracks):
    """The tracks that get a detection (ascending) and their fused ``z_f``, ``R_f`` (``fuse_at``)."""
    zf, rf, count = fuse_at(track, idx, z, r, n_tracks)
    upd = np.flatnonzero(count > 0)
    return upd, zf[upd], rf[upd]


@_jit
def mark_updated(upd, track, det, hit_now, t_hit, t_s, det_track, src, ids):
    """After an update: the tracks ``upd`` were hit at ``t_s``; each detection ``det`` (input
    index ``src[det]``) is recorded as its track's (``ids[track]``) in ``det_track``."""
    for m in upd:
        hit_now[m] = True
        t_hit[m] = t_s
    for i in range(det.shape[0]):
        det_track[src[det[i]]] = ids[track[i]]


@_jit
def weak_split(on_track, track, z, r, confirmed, lam, ratio, n_tracks):
    """Of the detections ``on_track`` given to the tracks ``track``: those of confirmed tracks
    whose fused covariance (from these detections) is wider than ``ratio`` times the track's
    own (``lam``: largest position variances) wait: returns ``(det, track)`` now, then waiting."""
    _, rf, count = fuse_at(track, on_track, z, r, n_tracks)
    weak = np.zeros(n_tracks, dtype=np.bool_)
    for m in range(n_tracks):
        if confirmed[m] and count[m] > 0:
            a, b, c = rf[m, 0], rf[m, 1], rf[m, 2]
            weak[m] = _eig(a, b, c) > ratio * lam[m]
    n_w = 0
    for i in range(track.shape[0]):
        if weak[track[i]]:
            n_w += 1
    n_k = track.shape[0] - n_w
    kd, kt = np.empty(n_k, dtype=_I64), np.empty(n_k, dtype=_I64)
    wd, wt = np.empty(n_w, dtype=_I64), np.empty(n_w, dtype=_I64)
    a = b = 0
    for i in range(track.shape[0]):
        if weak[track[i]]:
            wd[b], wt[b] = on_track[i], track[i]
            b += 1
        else:
            kd[a], kt[a] = on_track[i], track[i]
            a += 1
    return kd, kt, wd, wt


@_jit
def first_pass_targets(x, p, allies, wide_m2):
    """The first pass's targets: the tracks of moderate spread (largest position variance
    ``lam <= wide_m2``: ``tight``), then the allies (zero covariance). Returns ``lam`` (every
    track), ``tight``, the targets' positions and covariances ``[xx, xy, yy]``."""
    m, n_a = x.shape[0], allies.shape[0]
    lam = np.empty(m)
    n_tight = 0
    for i in range(m):
        lam[i] = _pos_var(p, i)
        if lam[i] <= wide_m2:
            n_tight += 1
    tight = np.empty(n_tight, dtype=_I64)
    pos = np.empty((n_tight + n_a, 2))
    cov = np.zeros((n_tight + n_a, 3))
    j = 0
    for i in range(m):
        if lam[i] <= wide_m2:
            tight[j] = i
            pos[j, 0], pos[j, 1] = x[i, 0], x[i, 1]
            cov[j, 0], cov[j, 1], cov[j, 2] = p[i, 0, 0], p[i, 0, 1], p[i, 1, 1]
            j += 1
    for a in range(n_a):
        pos[n_tight + a, 0], pos[n_tight + a, 1] = allies[a, 0], allies[a, 1]
    return lam, tight, pos, cov


@_jit
def rescue_pairs(x, p, cand, dv2, pos, cov, free, scan, gate_chi2):
    """A second pass's assignment problem: the detections ``free`` (of ``pos``, ``cov``, ``scan``)
    gated against the tracks ``cand``, their position covariance widened by ``dv2`` on the
    diagonal; returns the pairs' detections (indices into ``free``), columns
    ``scan * len(cand) + k`` and costs ``d2 + ln det S``."""
    n_c, n_f = cand.shape[0], free.shape[0]
    tp = np.empty((n_c, 2))
    tc = np.empty((n_c, 3))
    for k in range(n_c):
        m = cand[k]
        tp[k, 0], tp[k, 1] = x[m, 0], x[m, 1]
        tc[k, 0], tc[k, 1], tc[k, 2] = p[m, 0, 0] + dv2, p[m, 0, 1], p[m, 1, 1] + dv2
    dp = np.empty((n_f, 2))
    dc = np.empty((n_f, 3))
    for i in range(n_f):
        q = free[i]
        dp[i, 0], dp[i, 1] = pos[q, 0], pos[q, 1]
        dc[i, 0], dc[i, 1], dc[i, 2] = cov[q, 0], cov[q, 1], cov[q, 2]
    d, t, d2, ld = gate_pairs(dp, dc, tp, tc, gate_chi2)
    col = np.empty(d.shape[0], dtype=_I64)
    cost = np.empty(d.shape[0])
    for q in range(d.shape[0]):
        col[q] = scan[free[d[q]]] * n_c + t[q]
        cost[q] = d2[q] + ld[q]
    return d, col, cost


@_jit
def drop_friendly(ally_col, det, col, cost, src, det_track, friendly_code):
    """The detections the allies took (``ally_col >= 0``) are friendly: marked ``friendly_code``
    in ``det_track`` (by input index ``src``); returns the mask, their number, and the tracks'
    pairs ``det, col, cost`` without them (``pairs_without``)."""
    friendly = ally_col >= 0
    n = 0
    for i in range(friendly.shape[0]):
        if friendly[i]:
            det_track[src[i]] = friendly_code
            n += 1
    o_d, o_c, o_w = pairs_without(det, col, cost, friendly)
    return friendly, n, o_d, o_c, o_w


@_jit
def on_tracks(col_of_det, friendly, near_ally, tight, n_tight):
    """After the first pass: the detections given a track (in order) and its row
    (``tight[col % n_tight]``), and the detections left free (neither assigned, nor friendly,
    nor inside an ally's gate)."""
    k = col_of_det.shape[0]
    n_on = n_free = 0
    for i in range(k):
        if friendly[i]:
            continue
        if col_of_det[i] >= 0:
            n_on += 1
        elif not near_ally[i]:
            n_free += 1
    on = np.empty(n_on, dtype=_I64)
    ti = np.empty(n_on, dtype=_I64)
    free = np.empty(n_free, dtype=_I64)
    a = b = 0
    nt = max(n_tight, 1)
    for i in range(k):
        if friendly[i]:
            continue
        if col_of_det[i] >= 0:
            on[a], ti[a] = i, tight[col_of_det[i] % nt]
            a += 1
        elif not near_ally[i]:
            free[b] = i
            b += 1
    return on, ti, free


@_jit
def kf_predict(x, p, f, q):
    """Kalman predict of every row with one ``F``, ``Q`` (4, 4): ``x F^T``, ``F P F^T + Q``."""
    m = x.shape[0]
    x_new = np.empty_like(x)
    p_new = np.empty_like(p)
    t = np.empty((4, 4))
    for n in range(m):
        for i in range(4):
            acc = 0.0
            for k in range(4):
                acc += x[n, k] * f[i, k]
            x_new[n, i] = acc
        for i in range(4):  # t = F P
            for j in range(4):
                acc = 0.0
                for k in range(4):
                    acc += f[i, k] * p[n, k, j]
                t[i, j] = acc
        for i in range(4):  # F P F^T + Q
            for j in range(4):
                acc = 0.0
                for k in range(4):
                    acc += t[i, k] * f[j, k]
                p_new[n, i, j] = acc + q[i, j]
    return x_new, p_new


@_jit
def _kf_row(x, p, a, z, r, b, xo, po, c, y, s, k, ikh, t):
    """Update row ``a`` of ``x``, ``p`` with measurement ``b`` of ``z``, ``r`` into row ``c`` of
    ``xo``, ``po`` (Joseph form; ``xo``/``po`` may be ``x``/``p``: every read comes first); the
    innovation and ``S`` go to row ``b`` of ``y``, ``s``. ``k``, ``ikh``, ``t``: scratch."""
    s0, s1, s2 = p[a, 0, 0] + r[b, 0], p[a, 0, 1] + r[b, 1], p[a, 1, 1] + r[b, 2]
    s[b, 0], s[b, 1], s[b, 2] = s0, s1, s2
    det = s0 * s2 - s1 * s1
    i0, i1, i2 = s2 / det, -s1 / det, s0 / det
    y0, y1 = z[b, 0] - x[a, 0], z[b, 1] - x[a, 1]
    y[b, 0], y[b, 1] = y0, y1
    for i in range(4):
        k[i, 0] = p[a, i, 0] * i0 + p[a, i, 1] * i1
        k[i, 1] = p[a, i, 0] * i1 + p[a, i, 1] * i2
        for j in range(4):
            ikh[i, j] = (1.0 if i == j else 0.0) - (k[i, j] if j < 2 else 0.0)
    for i in range(4):  # t = (I - K H) P
        for j in range(4):
            acc = 0.0
            for q in range(4):
                acc += ikh[i, q] * p[a, q, j]
            t[i, j] = acc
    for i in range(4):
        xo[c, i] = x[a, i] + (k[i, 0] * y0 + k[i, 1] * y1)
    for i in range(4):  # (I - K H) P (I - K H)^T + K R K^T
        kr0 = k[i, 0] * r[b, 0] + k[i, 1] * r[b, 1]
        kr1 = k[i, 0] * r[b, 1] + k[i, 1] * r[b, 2]
        for j in range(4):
            acc = 0.0
            for q in range(4):
                acc += t[i, q] * ikh[j, q]
            po[c, i, j] = acc + (kr0 * k[j, 0] + kr1 * k[j, 1])
    for i in range(4):
        for j in range(i, 4):
            v = 0.5 * (po[c, i, j] + po[c, j, i])
            po[c, i, j] = po[c, j, i] = v


@_jit
def kf_update(x, p, z, r):
    """Kalman update of each row with a position measurement (``H = [I 0]``), Joseph form;
    returns new ``x`` (M, 4), ``P`` (M, 4, 4), the innovation ``y`` (M, 2) and ``S`` (M, 3)."""
    m = x.shape[0]
    x_new = np.empty_like(x)
    p_new = np.empty_like(p)
    y = np.empty((m, 2))
    s = np.empty((m, 3))
    k, ikh, t = np.empty((4, 2)), np.empty((4, 4)), np.empty((4, 4))
    for n in range(m):
        _kf_row(x, p, n, z, r, n, x_new, p_new, n, y, s, k, ikh, t)
    return x_new, p_new, y, s


@_jit
def kf_update_rows(x, p, idx, z, r):
    """``kf_update`` of the rows ``idx`` of ``x``, ``p`` in place (measurement n for row idx[n])."""
    m = idx.shape[0]
    y = np.empty((m, 2))
    s = np.empty((m, 3))
    k, ikh, t = np.empty((4, 2)), np.empty((4, 4)), np.empty((4, 4))
    for n in range(m):
        _kf_row(x, p, idx[n], z, r, n, x, p, idx[n], y, s, k, ikh, t)


@_jit
def presolve(det, col, cinv, n_col, cost, n_det):
    """The association's easy part (see ``association.assign``): unambiguous pairs and stars.
    ``cinv`` (values ``0..n_col-1``) labels the columns ``col``.

    Returns ``col_of_det`` (n_det,) with -1 where not (yet) assigned, the mask of pairs left
    for the solver, and the number of ambiguous pairs."""
    out = np.full(n_det, -1, dtype=_I64)
    n_p = det.shape[0]
    rest = np.zeros(n_p, dtype=np.bool_)
    if n_p == 0:
        return out, rest, 0
    # the per-column arrays (the column space is large: scans x targets) are initialised at the
    # pairs' columns only
    n_cand = np.zeros(n_det, dtype=_I64)
    c_count = np.empty(n_col, dtype=_I64)
    shared_det = np.empty(n_col, dtype=_I64)  # pairs of a column whose detection has other columns
    best_c = np.empty(n_col, dtype=_I64)  # cheapest pair of each star column
    for i in range(n_p):
        c_count[cinv[i]] = shared_det[cinv[i]] = 0
        best_c[cinv[i]] = -1
    for i in range(n_p):
        n_cand[det[i]] += 1
        c_count[cinv[i]] += 1
    shared_col = np.zeros(n_det, dtype=_I64)  # pairs of a detection whose column others share
    n_amb = 0
    for i in range(n_p):
        nc, cc = n_cand[det[i]], c_count[cinv[i]]
        if nc == 1 and cc == 1:
            out[det[i]] = col[i]
        else:
            n_amb += 1
            if cc > 1:
                shared_col[det[i]] += 1
            if nc > 1:
                shared_det[cinv[i]] += 1
    if n_amb == 0:
        return out, rest, 0
    best_d = np.full(n_det, -1, dtype=_I64)  # cheapest pair of each star detection
    for i in range(n_p):
        d, c = det[i], cinv[i]
        if n_cand[d] == 1 and c_count[c] == 1:
            continue
        if shared_col[d] == 0:
            if best_d[d] < 0 or cost[i] < cost[best_d[d]]:
                best_d[d] = i
        elif shared_det[c] == 0:
            if best_c[c] < 0 or cost[i] < cost[best_c[c]]:
                best_c[c] = i
        else:
            rest[i] = True
    for d in range(n_det):
        if best_d[d] >= 0:
            out[d] = col[best_d[d]]
    for i in range(n_p):
        if best_c[cinv[i]] == i:
            out[det[i]] = col[i]
    return out, rest, n_amb


@_jit
def _compact(vals, n_max):
    """Distinct values (ascending) of ``vals`` (each in ``0..n_max-1``) and each one's index among
    them. Touches only the entries of ``vals`` in its ``n_max`` scratch (no O(n_max) pass)."""
    label = np.empty(n_max, dtype=_I64)
    for v in vals:
        label[v] = -1
    uniq = np.empty(vals.shape[0], dtype=_I64)
    n = 0
    for v in vals:
        if label[v] == -1:
            label[v] = 0
            uniq[n] = v
            n += 1
    uniq = np.sort(uniq[:n])
    for j in range(n):
        label[uniq[j]] = j
    inv = np.empty(vals.shape[0], dtype=_I64)
    for i in range(vals.shape[0]):
        inv[i] = label[vals[i]]
    return uniq, inv


@_jit
def rest_problem(det, cinv, cost, rest, n_det, n_col):
    """The pairs ``rest`` (a mask) that the pre-solve left: distinct detections and column labels
    (ascending), each pair's row and column in them, and the pairs' costs."""
    n = 0
    for i in range(rest.shape[0]):
        if rest[i]:
            n += 1
    d = np.empty(n, dtype=_I64)
    c = np.empty(n, dtype=_I64)
    w = np.empty(n)
    j = 0
    for i in range(rest.shape[0]):
        if rest[i]:
            d[j], c[j], w[j] = det[i], cinv[i], cost[i]
            j += 1
    ur, ri = _compact(d, n_det)
    uc, ci = _compact(c, n_col)
    return ur, ri, uc, ci, w


@_jit
def _root(parent, v):
    while parent[v] != v:
        parent[v] = parent[parent[v]]
        v = parent[v]
    return v


@_jit
def _union(parent, i, j):
    """Join the sets of ``i`` and ``j`` (a set's root is its smallest member); False if one already."""
    ri, rj = _root(parent, i), _root(parent, j)
    if ri == rj:
        return False
    parent[max(ri, rj)] = min(ri, rj)
    return True


@_jit
def _components(parent):
    """The sets of ``parent`` numbered by their smallest member: label of every node, and count."""
    n = parent.shape[0]
    label = np.empty(n, dtype=_I64)
    n_comp = 0
    for v in range(n):
        r = _root(parent, v)  # <= v: its label is known
        if r == v:
            label[v] = n_comp
            n_comp += 1
        else:
            label[v] = label[r]
    return label, n_comp


@_jit
def _by_label(label, n_labels):
    """Indices grouped by label: ``order[first[k]:first[k + 1]]`` are those of label ``k``, ascending."""
    order = np.argsort(label, kind="mergesort")
    first = np.zeros(n_labels + 1, dtype=_I64)
    for q in range(label.shape[0]):
        first[label[q] + 1] += 1
    for k in range(n_labels):
        first[k + 1] += first[k]
    return order, first


@_jit
def birth_clusters(pos, cov, scan, gate_chi2):
    """``initiator.births``: the new tracks' fused positions (B, 2) and covariances (B, 3) from
    the leftover detections ``pos``, ``cov`` (their scans ``scan``), and each detection's birth
    index (-1: it waits).

    Two detections of different scans are linked when they gate each other under ``R_i + R_j``
    (found through ``strip_pairs`` with the bound ``sqrt(gate (lam_i + max lam))``); clusters are
    the connected components, numbered by their first detection. A cluster with two detections
    of one scan: each detection of its largest scan (the first of equals) starts alone, its other
    detections wait. Births are numbered by cluster, then seeds in order."""
    n = pos.shape[0]
    member = np.full(n, -1, dtype=_I64)
    if n == 0:
        return np.zeros((0, 2)), np.zeros((0, 3)), member
    lam = np.empty(n)
    lam_max = -np.inf
    for i in range(n):
        lam[i] = _eig(cov[i, 0], cov[i, 1], cov[i, 2])
        if not lam[i] <= lam_max:  # NaN propagates, as numpy's max
            lam_max = lam[i]
    radius = np.empty(n)
    for i in range(n):
        radius[i] = math.sqrt(gate_chi2 * (lam[i] + lam_max))
    a, b = strip_pairs(pos, pos, radius)
    parent = np.arange(n)
    edges = 0
    for q in range(a.shape[0]):
        i, j = a[q], b[q]
        if i >= j or scan[i] == scan[j]:
            continue
        s0, s1, s2 = cov[i, 0] + cov[j, 0], cov[i, 1] + cov[j, 1], cov[i, 2] + cov[j, 2]
        if _mahalanobis2(pos[i, 0] - pos[j, 0], pos[i, 1] - pos[j, 1], s0, s1, s2, s0 * s2 - s1 * s1) <= gate_chi2:
            _union(parent, i, j)
            edges += 1
    labels = np.arange(n)
    n_comp = n
    if edges:
        labels, n_comp = _components(parent)
        # clusters with two detections of one scan: in label order, by member order
        by_comp, first = _by_label(labels, n_comp)
        next_label = n_comp
        for c in range(n_comp):
            members = by_comp[first[c] : first[c + 1]]
            if members.size < 2:
                continue
            sc = np.sort(scan[members])
            best, best_n, run = sc[0], 1, 1
            for q in range(1, sc.size):
                run = run + 1 if sc[q] == sc[q - 1] else 1
                if run > best_n:
                    best, best_n = sc[q], run
            if best_n < 2:
                continue
            for v in members:
                if scan[v] == best:
                    labels[v] = next_label
                    next_label += 1
                else:
                    labels[v] = -1
        n_comp = next_label
    n_used = 0
    for v in range(n):
        if labels[v] >= 0:
            n_used += 1
    used = np.empty(n_used, dtype=_I64)
    lab = np.empty(n_used, dtype=_I64)
    j = 0
    for v in range(n):
        if labels[v] >= 0:
            used[j], lab[j] = v, labels[v]
            j += 1
    ulab, inv = _compact(lab, n_comp)
    z, r, _ = fuse_at(inv, used, pos, cov, ulab.shape[0])
    for j in range(n_used):
        member[used[j]] = inv[j]
    return z, r, member


@_jit
def lsap(cost):
    """Minimum-cost assignment of a dense ``(nr, nc)`` matrix: ``rows, cols`` of the ``min(nr,
    nc)`` pairs, by row. scipy's ``linear_sum_assignment`` (the shortest augmenting path of
    Crouse 2016, as scipy implements it: the same steps in the same order, so the same
    solution, ties included), for finite costs. The costs are used as given: the scipy
    installed here (1.17) does not shift them by their minimum first, and with that shift the
    rounding of the reduced costs differs, which broke exact ties between identical rows the
    other way (``tests/estimator/test_association.py``)."""
    nr0, nc0 = cost.shape
    transpose = nc0 < nr0
    c = cost.T.copy() if transpose else cost.copy()
    nr, nc = c.shape
    if nr == 0 or nc == 0:
        return np.zeros(0, dtype=_I64), np.zeros(0, dtype=_I64)
    u = np.zeros(nr)
    v = np.zeros(nc)
    spc = np.empty(nc)
    path = np.full(nc, -1, dtype=_I64)
    col4row = np.full(nr, -1, dtype=_I64)
    row4col = np.full(nc, -1, dtype=_I64)
    sr = np.zeros(nr, dtype=np.bool_)
    sc = np.zeros(nc, dtype=np.bool_)
    remaining = np.empty(nc, dtype=_I64)
    for cur in range(nr):
        # the shortest augmenting path from row ``cur``
        min_val = 0.0
        n_rem = nc
        for it in range(nc):
            remaining[it] = nc - it - 1
        sr[:] = False
        sc[:] = False
        spc[:] = np.inf
        sink = -1
        i = cur
        while sink == -1:
            index = -1
            lowest = np.inf
            sr[i] = True
            for it in range(n_rem):
                j = remaining[it]
                r = min_val + c[i, j] - u[i] - v[j]
                if r < spc[j]:
                    path[j] = i
                    spc[j] = r
                if spc[j] < lowest or (spc[j] == lowest and row4col[j] == -1):
                    lowest = spc[j]
                    index = it
            min_val = lowest
            if min_val == np.inf or index < 0:  # infeasible (not with finite costs)
                return np.zeros(0, dtype=_I64), np.zeros(0, dtype=_I64)
            j = remaining[index]
            if row4col[j] == -1:
                sink = j
            else:
                i = row4col[j]
            sc[j] = True
            n_rem -= 1
            remaining[index] = remaining[n_rem]
        # update the dual variables
        u[cur] += min_val
        for i in range(nr):
            if sr[i] and i != cur:
                u[i] += min_val - spc[col4row[i]]
        for j in range(nc):
            if sc[j]:
                v[j] -= min_val - spc[j]
        # augment the previous solution
        j = sink
        while True:
            i = path[j]
            row4col[j] = i
            col4row[i], j = j, col4row[i]
            if i == cur:
                break
    if not transpose:
        return np.arange(nr), col4row
    order = np.argsort(col4row)
    return col4row[order], order


@_jit
def assign_rounds(cost, free):
    """The rows ``free`` of ``cost`` assigned in rounds, each ``lsap`` of the rows still free,
    until every one has a column: every column covered, then doubled up (the tactics' threat
    assignment). Returns ``ok`` (False when a cost is not finite: ``lsap`` is for finite costs,
    nothing is assigned) and the column of each row of ``cost`` (-1 for the rows not in ``free``)."""
    out = np.full(cost.shape[0], -1, dtype=_I64)
    for q in range(free.shape[0]):
        for j in range(cost.shape[1]):
            if not np.isfinite(cost[free[q], j]):
                return False, out
    f = free.copy()
    while f.shape[0]:
        sub = np.empty((f.shape[0], cost.shape[1]))
        for q in range(f.shape[0]):
            for j in range(cost.shape[1]):
                sub[q, j] = cost[f[q], j]
        rows, cols = lsap(sub)
        for q in range(rows.shape[0]):
            out[f[rows[q]]] = cols[q]
        if rows.shape[0] == f.shape[0] or rows.shape[0] == 0:
            break
        keep = np.ones(f.shape[0], dtype=np.bool_)
        for q in range(rows.shape[0]):
            keep[rows[q]] = False
        f = f[keep]
    return True, out


@_jit
def _solve_dense(ri, ci, w, nr, nc, infeasible):
    """Rows and columns (labels ``0..nr-1``, ``0..nc-1``) of the min-cost matching of the pairs
    ``(ri, ci)`` of costs ``w``: a dense matrix (``infeasible`` off the pairs; the cheapest of
    repeated pairs), ``lsap``, the pairs that are real."""
    m = np.full((nr, nc), infeasible)
    fill_min(m, ri, ci, w)
    a, b = lsap(m)
    n = 0
    for q in range(a.shape[0]):
        if m[a[q], b[q]] < infeasible:
            a[n], b[n] = a[q], b[q]
            n += 1
    return a[:n], b[:n]


@_jit
def assign_pairs(det, col, cinv, n_col, cost, n_det, dense_limit, infeasible):
    """``association.assign`` in one pass: the pre-solve, then what is left as one dense problem
    (at most ``dense_limit`` entries) or one per connected cluster. ``cinv`` (values
    ``0..n_col-1``) labels the columns ``col``. Returns ``col_of_det`` (-1: none), the number
    of ambiguous pairs and of clusters solved."""
    out, rest, n_amb = presolve(det, col, cinv, n_col, cost, n_det)
    if n_amb == 0:
        return out, n_amb, 0
    n_rest = 0
    for q in range(rest.shape[0]):
        if rest[q]:
            n_rest += 1
    if n_rest == 0:
        return out, n_amb, 0
    ur, ri, uc, ci, w = rest_problem(det, cinv, cost, rest, n_det, n_col)
    col_of = np.empty(n_col, dtype=_I64)  # a label's column, at the labels of the pairs only
    for q in range(det.shape[0]):
        col_of[cinv[q]] = col[q]
    nr, nc = ur.shape[0], uc.shape[0]
    if nr * nc <= dense_limit:
        a, b = _solve_dense(ri, ci, w, nr, nc, infeasible)
        for q in range(a.shape[0]):
            out[ur[a[q]]] = col_of[uc[b[q]]]
        return out, n_amb, 1
    # clusters: connected components of rows and columns (nodes 0..nr-1, nr..nr+nc-1)
    parent = np.arange(nr + nc)
    for q in range(ri.shape[0]):
        _union(parent, ri[q], nr + ci[q])
    comp, n_comp = _components(parent)
    lab = np.empty(ri.shape[0], dtype=_I64)
    for q in range(ri.shape[0]):
        lab[q] = comp[ri[q]]
    order, first = _by_label(lab, n_comp)
    for k in range(n_comp):
        sel = order[first[k] : first[k + 1]]
        if sel.size == 0:
            continue
        rows_k, rinv = _compact(ri[sel], nr)
        cols_k, cinv_k = _compact(ci[sel], nc)
        a, b = _solve_dense(rinv, cinv_k, w[sel], rows_k.shape[0], cols_k.shape[0], infeasible)
        for q in range(a.shape[0]):
            out[ur[rows_k[a[q]]]] = col_of[uc[cols_k[b[q]]]]
    return out, n_amb, n_comp


@_jit
def labels_fit(hi, n):
    """``association.assign``'s choice for ``n`` pairs whose largest column label is ``hi``: the
    columns serve as their own labels unless they are sparse (then ``np.unique`` numbers them)."""
    return hi <= 64 * max(n, 1024)


@_jit
def _labels_dense(col):
    """``labels_fit`` of the columns ``col``, and how many labels they use (``hi + 1``)."""
    hi = 0
    for q in range(col.shape[0]):
        if col[q] > hi:
            hi = col[q]
    return labels_fit(hi, col.shape[0]), hi + 1


@_jit
def first_pass(x, p, allies, wide_m2, pos, cov, scan, src, det_track, gate_chi2, ally_gate_chi2, n_det, friendly_code,
               dense_limit, infeasible):
    """``Tracker._process``'s first pass in one call: ``first_pass_targets``, ``gate_pairs``
    (under the wider of the two gates), ``split_pairs``, the allies' ``assign_pairs``,
    ``drop_friendly`` (which marks ``det_track``), the tracks' ``assign_pairs`` and
    ``on_tracks``, as ``association.assign`` calls them. The first value is False, and nothing
    is marked, when a problem's columns are sparse (``assign`` numbers them with ``np.unique``
    then: the caller takes the step-by-step path). Returns ``ok, lam, n_tight, n_friendly,
    n_ambiguous, on_track, track, free``."""
    lam, tight, tgt_pos, tgt_cov = first_pass_targets(x, p, allies, wide_m2)
    n_tight = tight.shape[0]
    d, t, d2, logdet = gate_pairs(pos, cov, tgt_pos, tgt_cov, max(gate_chi2, ally_gate_chi2))
    ad, ac, aw, near_ally, td, tc, tw = split_pairs(d, t, d2, logdet, scan, n_tight, allies.shape[0], gate_chi2,
                                                    ally_gate_chi2, n_det)
    zi = np.zeros(0, dtype=_I64)
    dense_a, n_col_a = _labels_dense(ac)
    if not dense_a:
        return False, lam, n_tight, 0, 0, zi, zi, zi
    ally_col, _, _ = assign_pairs(ad, ac, ac, n_col_a, aw, n_det, dense_limit, infeasible)
    # the labels of the tracks' pairs without the friendly detections, checked before anything is marked
    hi, m = 0, 0
    for q in range(td.shape[0]):
        if ally_col[td[q]] < 0:
            m += 1
            if tc[q] > hi:
                hi = tc[q]
    if not labels_fit(hi, m):
        return False, lam, n_tight, 0, 0, zi, zi, zi
    friendly, n_friendly, td, tc, tw = drop_friendly(ally_col, td, tc, tw, src, det_track, friendly_code)
    col_of_det, n_amb, _ = assign_pairs(td, tc, tc, hi + 1, tw, n_det, dense_limit, infeasible)
    on_track, ti, free = on_tracks(col_of_det, friendly, near_ally, tight, n_tight)
    return True, lam, n_tight, n_friendly, n_amb, on_track, ti, free


@_jit
def fill_min(m, ri, ci, cost):
    """``m[ri, ci] = min(m[ri, ci], cost)`` pair by pair (``np.minimum.at``)."""
    for i in range(ri.shape[0]):
        m[ri[i], ci[i]] = min(m[ri[i], ci[i]], cost[i])


@_jit
def flatten(pos, scan_pos, lens, scan_kind, payload, max_abs, n_kinds, rf_code):
    """Per-detection arrays of a tick from the concatenated detections of its scans: keeps the
    detections with every coordinate within ``max_abs`` (NaN fails); payloads outside 0..3
    become -1. Returns ``pos, sensor_pos, scan, kind, payload, src, n_bad`` and the positions of
    the RF scans' sensors; ``n_bad`` is -1 (and the arrays empty) when the scans themselves are
    malformed: a kind outside ``0..n_kinds-1``, a sensor position out of bounds, a negative
    length, or lengths that do not add up to the detections."""
    k, n_s = pos.shape[0], lens.shape[0]
    total = 0
    n_rf = 0
    for s in range(n_s):
        if not (0 <= scan_kind[s] < n_kinds and lens[s] >= 0 and abs(scan_pos[s, 0]) <= max_abs
                and abs(scan_pos[s, 1]) <= max_abs):
            total = -1
            break
        total += lens[s]
        if scan_kind[s] == rf_code:
            n_rf += 1
    if total != k:
        e = np.zeros(0, dtype=_I64)
        return np.zeros((0, 2)), np.zeros((0, 2)), e, e.copy(), e.copy(), e.copy(), -1, np.zeros((0, 2))
    rf = np.empty((n_rf, 2))
    j = 0
    for s in range(n_s):
        if scan_kind[s] == rf_code:
            rf[j, 0], rf[j, 1] = scan_pos[s, 0], scan_pos[s, 1]
            j += 1
    o_pos = np.empty((k, 2))
    o_spos = np.empty((k, 2))
    o_scan = np.empty(k, dtype=_I64)
    o_kind = np.empty(k, dtype=_I64)
    o_pay = np.empty(k, dtype=_I64)
    o_src = np.empty(k, dtype=_I64)
    n = 0
    i = 0
    for s in range(n_s):
        sx, sy = scan_pos[s, 0], scan_pos[s, 1]
        for _ in range(lens[s]):
            x, y = pos[i, 0], pos[i, 1]
            if abs(x) <= max_abs and abs(y) <= max_abs:
                o_pos[n, 0], o_pos[n, 1] = x, y
                o_spos[n, 0], o_spos[n, 1] = sx, sy
                o_scan[n] = s
                o_kind[n] = scan_kind[s]
                p = payload[i]
                o_pay[n] = p if 0 <= p <= 3 else -1
                o_src[n] = i
                n += 1
            i += 1
    return o_pos[:n], o_spos[:n], o_scan[:n], o_kind[:n], o_pay[:n], o_src[:n], k - n, rf


@_jit
def payload_of(prob, confident_prob):
    """The most probable class of each row of ``prob`` (M, C) (the first of equals), -1 where
    its probability is below ``confident_prob``."""
    out = np.empty(prob.shape[0], dtype=_I64)
    for m in range(prob.shape[0]):
        best = 0
        for c in range(1, prob.shape[1]):
            if prob[m, c] > prob[m, best]:
                best = c
        out[m] = best if prob[m, best] >= confident_prob else -1
    return out


@_jit
def reported_confirmed(confirmed, p, max_var, onboard, t_hit, t_s, coast_onboard_s):
    """Confirmed tracks reported as such: position spread within ``max_var``, and, for tracks
    seen only by onboard sensors, updated within ``coast_onboard_s``."""
    out = np.empty(confirmed.shape[0], dtype=np.bool_)
    for m in range(confirmed.shape[0]):
        out[m] = confirmed[m] and _pos_var(p, m) <= max_var and not (onboard[m] and t_s - t_hit[m] > coast_onboard_s)
    return out


@_jit
def snapshot(ids, x, p, prob, confident_prob, confirmed, max_var, onboard, t_hit, t_s, coast_onboard_s, gcs, age, hits):
    """``Tracker._make_snapshot``'s arrays, copies of the tracker's: ids, positions, velocities,
    covariances, the payload decision (``payload_of`` of ``prob``), the confirmed tracks as
    reported (``reported_confirmed``), GCS control, ages, hits and update times. Returns them in
    that order."""
    m = ids.shape[0]
    pos, vel = np.empty((m, 2)), np.empty((m, 2))
    for q in range(m):
        pos[q, 0], pos[q, 1], vel[q, 0], vel[q, 1] = x[q, 0], x[q, 1], x[q, 2], x[q, 3]
    return (ids.copy(), pos, vel, p.copy(), payload_of(prob, confident_prob),
            reported_confirmed(confirmed, p, max_var, onboard, t_hit, t_s, coast_onboard_s), gcs.copy(), age.copy(),
            hits.copy(), t_hit.copy())


@_jit
def classify(track, det, kind, payload, onboard, gcs, rf_now, logp, eo_code, rf_code, gr_code, log_p, log_q, log_floor):
    """``Tracker._classify`` in place: onboard/ground flags, GCS control from RF, and the
    payload update of ``classify`` (log-probabilities ``logp`` (M, 4); the likelihoods from
    ``classify.log_likelihoods``) of the tracks ``track`` from the detections ``det`` (their
    ``kind`` and ``payload``)."""
    m, n_cls = logp.shape
    seen = np.zeros(m, dtype=np.bool_)
    onb = np.zeros(m, dtype=np.bool_)
    counts = np.zeros((m, n_cls))
    any_eo = False
    for i in range(track.shape[0]):
        t, k, pl = track[i], kind[det[i]], payload[det[i]]
        seen[t] = True
        if k != gr_code:
            onb[t] = True
        if k == eo_code and pl >= 0:
            counts[t, pl] += 1.0
            any_eo = True
        if k == rf_code:
            gcs[t] = True
            rf_now[t] = True
    for t in range(m):
        if seen[t]:
            onboard[t] = onb[t]
    if not any_eo:
        return
    for t in range(m):
        n = 0.0
        for c in range(n_cls):
            n += counts[t, c]
        if n == 0.0:  # no report: the update is the identity
            continue
        hi = -np.inf
        for c in range(n_cls):
            logp[t, c] = logp[t, c] + counts[t, c] * log_p + (n - counts[t, c]) * log_q
            hi = max(hi, logp[t, c])
        total = 0.0
        for c in range(n_cls):
            logp[t, c] -= hi
            total += math.exp(logp[t, c])
        lt = math.log(total)
        total = 0.0
        for c in range(n_cls):  # normalise, floor, normalise again
            logp[t, c] = max(logp[t, c] - lt, log_floor)
            total += math.exp(logp[t, c])
        lt = math.log(total)
        for c in range(n_cls):
            logp[t, c] -= lt


@_jit
def detection_cov(sensor_pos, pos, var_r, var_c_per_m2, min_var):
    """``measurement.detection_cov``: R of every detection as ``(K, 3)`` rows ``[xx, xy, yy]``."""
    k = pos.shape[0]
    out = np.empty((k, 3))
    for i in range(k):
        dx, dy = pos[i, 0] - sensor_pos[i, 0], pos[i, 1] - sensor_pos[i, 1]
        r2 = dx**2 + dy**2
        r = math.sqrt(r2)
        if r > 1e-9:
            ux, uy = dx / r, dy / r
        else:
            ux, uy = 1.0, 0.0
        vc = r2 * var_c_per_m2 + min_var
        out[i, 0] = var_r * ux * ux + vc * uy * uy
        out[i, 1] = (var_r - vc) * ux * uy
        out[i, 2] = var_r * uy * uy + vc * ux * ux
    return out


@_jit
def duplicates(x, p, alive, hits, ids, merge_chi2, pos_var, vel_var, wide_m2):
    """``Tracker._duplicates``: tracks close in position and velocity to a better one (more hits,
    then older), among the ``alive`` tracks no wider than ``wide_m2``."""
    m = x.shape[0]
    out = np.zeros(m, dtype=np.bool_)
    ok = np.zeros(m, dtype=np.bool_)
    lam_max = 0.0
    for i in range(m):
        lam = _pos_var(p, i)
        ok[i] = alive[i] and math.isfinite(lam) and lam <= wide_m2
        if ok[i]:
            lam_max = max(lam_max, lam)
    # d^2 <= merge_chi2 needs |dx|, |dy| <= radius: the neighbours come from a grid of cells
    radius = math.sqrt(merge_chi2 * (2.0 * lam_max + pos_var))
    order, start, x0, y0, inv, ncx, ncy = _grid(x[:, :2].copy(), 2.0 * radius)
    for i in range(m):
        if not ok[i]:
            continue
        cx0, cx1 = _span(x[i, 0], radius, x0, inv, ncx)
        cy0, cy1 = _span(x[i, 1], radius, y0, inv, ncy)
        if cx1 < cx0:
            continue
        for cy in range(cy0, cy1 + 1):
            for jj in range(start[cy * ncx + cx0], start[cy * ncx + cx1 + 1]):
                j = order[jj]
                if j <= i or not ok[j]:
                    continue
                _merge_pair(x, p, hits, ids, i, j, merge_chi2, pos_var, vel_var, out)
    return out


@_jit
def _merge_pair(x, p, hits, ids, i, j, merge_chi2, pos_var, vel_var, out):
    """Mark the worse of tracks i and j when they are close in position and velocity."""
    s0 = p[i, 0, 0] + p[j, 0, 0] + pos_var
    s1 = p[i, 0, 1] + p[j, 0, 1]
    s2 = p[i, 1, 1] + p[j, 1, 1] + pos_var
    a, b = x[i, 0] - x[j, 0], x[i, 1] - x[j, 1]
    if not _mahalanobis2(a, b, s0, s1, s2, s0 * s2 - s1 * s1) <= merge_chi2:
        return
    s0 = p[i, 2, 2] + p[j, 2, 2] + vel_var
    s1 = p[i, 2, 3] + p[j, 2, 3]
    s2 = p[i, 3, 3] + p[j, 3, 3] + vel_var
    a, b = x[i, 2] - x[j, 2], x[i, 3] - x[j, 3]
    if not _mahalanobis2(a, b, s0, s1, s2, s0 * s2 - s1 * s1) <= merge_chi2:
        return
    j_better = hits[j] > hits[i] or (hits[j] == hits[i] and ids[j] < ids[i])
    out[i if j_better else j] = True


@_jit
def ground_radar_beams(pos, spos, scan, kind, gr_code):
    """Per ground-radar scan with at least 3 detections: ``[sensor x, sensor y, centre, lo, hi]``
    (the centre of its detections' bearings and their angular extent about it), scans in order."""
    k = pos.shape[0]
    n_scan = 0
    for i in range(k):
        n_scan = max(n_scan, scan[i] + 1)
    count = np.zeros(n_scan, dtype=_I64)
    sin_sum = np.zeros(n_scan)
    cos_sum = np.zeros(n_scan)
    first = np.full(n_scan, -1, dtype=_I64)
    for i in range(k):
        if kind[i] == gr_code:
            s = scan[i]
            a = math.atan2(pos[i, 1] - spos[i, 1], pos[i, 0] - spos[i, 0])
            count[s] += 1
            sin_sum[s] += math.sin(a)
            cos_sum[s] += math.cos(a)
            if first[s] < 0:
                first[s] = i
    n_b = 0
    for s in range(n_scan):
        if count[s] >= 3:
            n_b += 1
    out = np.empty((n_b, 5))
    row = np.full(n_scan, -1, dtype=_I64)
    j = 0
    for s in range(n_scan):
        if count[s] >= 3:
            i = first[s]
            out[j, 0], out[j, 1] = spos[i, 0], spos[i, 1]
            out[j, 2] = math.atan2(sin_sum[s] / count[s], cos_sum[s] / count[s])
            out[j, 3], out[j, 4] = np.inf, -np.inf
            row[s] = j
            j += 1
    for i in range(k):
        if kind[i] == gr_code and row[scan[i]] >= 0:
            r = row[scan[i]]
            a = math.atan2(pos[i, 1] - spos[i, 1], pos[i, 0] - spos[i, 0])
            rel = (a - out[r, 2] + math.pi) % (2 * math.pi) - math.pi
            out[r, 3] = min(out[r, 3], rel)
            out[r, 4] = max(out[r, 4], rel)
    return out


@_jit
def in_beam(pos, beams, max_range_m, margin_rad):
    """Positions inside a beam of ``ground_radar_beams`` (``margin_rad`` inside its edges, within
    ``max_range_m`` of its radar)."""
    out = np.zeros(pos.shape[0], dtype=np.bool_)
    for b in range(beams.shape[0]):
        for i in range(pos.shape[0]):
            dx, dy = pos[i, 0] - beams[b, 0], pos[i, 1] - beams[b, 1]
            rel = (math.atan2(dy, dx) - beams[b, 2] + math.pi) % (2 * math.pi) - math.pi
            if beams[b, 3] + margin_rad <= rel <= beams[b, 4] - margin_rad and math.hypot(dx, dy) <= max_range_m:
                out[i] = True
    return out


@_jit
def split_pairs(d, t, d2, logdet, scan, n_tight, n_allies, gate_chi2, ally_gate_chi2, n_det):
    """The first pass's gated pairs (targets ``0..n_tight-1`` tracks, then the allies) split
    into the allies' assignment problem (columns ``scan * n_allies + ally``) and the tracks'
    (columns ``scan * n_tight + track``), each pair under its own gate, costs ``d2 + ln det S``;
    also which detections are inside an ally's gate. Pairs keep their order."""
    n = d.shape[0]
    a_d = np.empty(n, dtype=_I64)
    a_c = np.empty(n, dtype=_I64)
    a_w = np.empty(n)
    t_d = np.empty(n, dtype=_I64)
    t_c = np.empty(n, dtype=_I64)
    t_w = np.empty(n)
    near = np.zeros(n_det, dtype=np.bool_)
    na = nt = 0
    n_a, n_t = max(n_allies, 1), max(n_tight, 1)
    for i in range(n):
        if t[i] >= n_tight:
            if d2[i] <= ally_gate_chi2:
                a_d[na], a_c[na], a_w[na] = d[i], scan[d[i]] * n_a + (t[i] - n_tight), d2[i] + logdet[i]
                near[d[i]] = True
                na += 1
        elif d2[i] <= gate_chi2:
            t_d[nt], t_c[nt], t_w[nt] = d[i], scan[d[i]] * n_t + t[i], d2[i] + logdet[i]
            nt += 1
    return a_d[:na], a_c[:na], a_w[:na], near, t_d[:nt], t_c[:nt], t_w[:nt]


@_jit
def pairs_without(det, col, cost, drop):
    """The pairs whose detection is not in ``drop`` (a mask over detections), in order."""
    keep = 0
    for i in range(det.shape[0]):
        if not drop[det[i]]:
            keep += 1
    o_d = np.empty(keep, dtype=_I64)
    o_c = np.empty(keep, dtype=_I64)
    o_w = np.empty(keep)
    j = 0
    for i in range(det.shape[0]):
        if not drop[det[i]]:
            o_d[j], o_c[j], o_w[j] = det[i], col[i], cost[i]
            j += 1
    return o_d, o_c, o_w


@_jit
def life_cycle(hist, hit, age, hits, confirmed, t_hit, x, p, gcs, rf_now, rf_miss, gr_miss, rf_sensors, beams, t_s,
               confirm_n, confirm_m, max_var, max_coast_s, rf_max_misses, rf_range_m, gr_max_misses, gr_range_m,
               ids, merge_chi2, merge_pos_var, merge_vel_var, wide_m2):
    """``Tracker._life_cycle``: M-of-N confirmation and the hit and miss counters (in place), and
    which tracks live on: finite, not too wide, confirmed or young, not coasting too long, not
    missed by RF sensors in range or inside a ground radar's beam ``rf_max_misses`` /
    ``gr_max_misses`` ticks in a row (0: no such test), and, when ``merge_chi2 > 0``, not a
    duplicate of a better one among those (``duplicates``). Returns ``keep, merged, deleted``:
    the tracks that live on and how many were merged and deleted in all."""
    m = x.shape[0]
    keep = np.zeros(m, dtype=np.bool_)
    in_beam_all = in_beam(x[:, :2].copy(), beams, gr_range_m, 0.02) if gr_max_misses > 0 else keep
    mask = (1 << confirm_n) - 1
    for i in range(m):
        hist[i] = ((hist[i] << 1) | (1 if hit[i] else 0)) & mask
        age[i] += 1
        if hit[i]:
            hits[i] += 1
        bits, h = 0, hist[i]
        while h:
            bits += h & 1
            h >>= 1
        if bits >= confirm_m:
            confirmed[i] = True
        ok = True
        for j in range(4):
            ok = ok and math.isfinite(x[i, j])
            for k in range(4):
                ok = ok and math.isfinite(p[i, j, k])
        ok = ok and _pos_var(p, i) <= max_var
        ok = ok and (confirmed[i] or age[i] < confirm_n)
        ok = ok and (not confirmed[i] or t_s - t_hit[i] <= max_coast_s)
        if rf_max_misses > 0:
            expected = gcs[i] and not rf_now[i] and rf_sensors.shape[0] > 0
            if expected:
                d = np.inf
                for s in range(rf_sensors.shape[0]):
                    dx, dy = x[i, 0] - rf_sensors[s, 0], x[i, 1] - rf_sensors[s, 1]
                    d = min(d, math.sqrt(dx * dx + dy * dy))
                expected = not d > rf_range_m
            rf_miss[i] = 0 if rf_now[i] else rf_miss[i] + (1 if expected else 0)
            ok = ok and rf_miss[i] < rf_max_misses
        if gr_max_misses > 0:
            gr_miss[i] = 0 if hit[i] else gr_miss[i] + (1 if in_beam_all[i] else 0)
            ok = ok and gr_miss[i] < gr_max_misses
        keep[i] = ok
    merged = 0
    if merge_chi2 > 0 and m >= 2:
        dup = duplicates(x, p, keep, hits, ids, merge_chi2, merge_pos_var, merge_vel_var, wide_m2)
        for i in range(m):
            if dup[i]:
                merged += 1
                keep[i] = False
    deleted = 0
    for i in range(m):
        deleted += not keep[i]
    return keep, merged, deleted


def compile_all() -> None:
    """Compile (or load from the cache) every kernel with the argument types the tracker uses;
    ``make`` runs this once after installing, so that no process pays the compilation."""
    i, f2, f3, b = np.zeros(3, dtype=_I64), np.zeros((3, 2)), np.ones((3, 3)), np.zeros(3, dtype=np.bool_)
    x, p = np.zeros((3, 4)), np.tile(np.eye(4), (3, 1, 1))
    strip_pairs(f2, f2, np.ones(3))
    gate_pairs(f2, f3, f2, f3, 9.0)
    fuse(i, f2, f3, 3)
    kf_update(x, p, f2, f3)
    kf_update_rows(x.copy(), p.copy(), i, f2, f3)
    kf_predict(x, p, np.eye(4), np.eye(4))
    presolve(i, i, i, 1, np.zeros(3), 3)
    fill_min(np.zeros((1, 1)), i, i, np.zeros(3))
    rest_problem(i, i, np.zeros(3), b, 3, 1)
    flatten(f2, f2, np.array([3, 0, 0], dtype=_I64), i, i, 1e7, 4, 1)
    payload_of(np.ones((3, 4)), 0.5)
    reported_confirmed(b, p, 1.0, b, np.zeros(3), 1.0, 1.0)
    snapshot(i, x, p, np.zeros((3, 4)), 0.9, b, 1.0, b, np.zeros(3), 1.0, 1.0, b, i, i)
    classify(i, i, i, i, b.copy(), b.copy(), b.copy(), np.zeros((3, 4)), 2, 3, 0, -0.1, -1.0, -13.0)
    detection_cov(f2, f2, 1.0, 1.0, 0.01)
    duplicates(x, p, b, i, i, 4.0, 9.0, 1.0, 400.0)
    in_beam(f2, ground_radar_beams(f2, f2, i, i, 0), 1000.0, 0.02)
    life_cycle(i.copy(), b, i.copy(), i.copy(), b.copy(), np.zeros(3), x, p, b, b, i.copy(), i.copy(), f2,
               np.zeros((0, 5)), 1.0, 3, 2, 1e4, 5.0, 3, 1000.0, 3, 1000.0, i, 4.0, 9.0, 1.0, 400.0)
    a = split_pairs(i, i, np.zeros(3), np.zeros(3), i, 1, 1, 9.0, 9.0, 3)
    pairs_without(a[4], a[5], a[6], b)
    upd = fused_updates(i, i, f2, f3, 3)[0]
    mark_updated(upd, i, i, b.copy(), np.zeros(3), 1.0, i.copy(), i, i)
    weak_split(i, i, f2, f3, b, np.zeros(3), 4.0, 3)
    lam, tight, _, _ = first_pass_targets(x, p, f2, 400.0)
    fr = drop_friendly(i, a[4], a[5], a[6], i, i.copy(), -2)
    on_tracks(i, fr[0], b, tight, tight.size)
    birth_clusters(f2, f3, i, 16.0)
    lsap(np.ones((2, 3)))
    assign_rounds(np.ones((3, 2)), np.arange(3))
    labels_fit(1, 1)
    rescue_pairs(x, p, i, 1.0, f2, f3, i, i, 16.0)
    assign_pairs(i, i, i, 1, np.zeros(3), 3, 100, 1e9)
    first_pass(x, p, f2, 400.0, f2, f3, i, i, i.copy(), 16.0, 9.0, 3, -2, 100, 1e9)


if __name__ == "__main__":
    compile_all()
