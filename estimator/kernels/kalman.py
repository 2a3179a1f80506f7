"""Compiled ``estimator.kalman``: the Kalman predict and update, row by row, and the fusion of a
track's detections. The equations are in ``estimator/kalman.py``; these loops do its arithmetic
in its order."""

from __future__ import annotations

import numpy as np

from estimator.kernels.base import I64, jit


@jit
def predict(x, p, f, q):
    """``kalman.predict``: every row with one ``F``, ``Q`` (4, 4): ``x F^T``, ``F P F^T + Q``."""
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


@jit
def _update_row(x, p, a, z, r, b, xo, po, c, y, s, k, ikh, t):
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


@jit
def update(x, p, z, r):
    """``kalman.update``: each row with a position measurement (``H = [I 0]``), Joseph form;
    returns new ``x`` (M, 4), ``P`` (M, 4, 4), the innovation ``y`` (M, 2) and ``S`` (M, 3)."""
    m = x.shape[0]
    x_new = np.empty_like(x)
    p_new = np.empty_like(p)
    y = np.empty((m, 2))
    s = np.empty((m, 3))
    k, ikh, t = np.empty((4, 2)), np.empty((4, 4)), np.empty((4, 4))
    for n in range(m):
        _update_row(x, p, n, z, r, n, x_new, p_new, n, y, s, k, ikh, t)
    return x_new, p_new, y, s


@jit
def update_rows(x, p, idx, z, r):
    """``kalman.update_rows``: ``update`` of the rows ``idx`` of ``x``, ``p`` in place."""
    m = idx.shape[0]
    y = np.empty((m, 2))
    s = np.empty((m, 3))
    k, ikh, t = np.empty((4, 2)), np.empty((4, 4)), np.empty((4, 4))
    for n in range(m):
        _update_row(x, p, idx[n], z, r, n, x, p, idx[n], y, s, k, ikh, t)


@jit
def fuse_at(track, idx, z, r, n_tracks):
    """``fuse_measurements`` of the detections ``idx`` (rows of ``z``, ``r``) into their tracks ``track``."""
    acc = np.zeros((n_tracks, 5))
    count = np.zeros(n_tracks, dtype=I64)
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


@jit
def fuse_measurements(track, z, r, n_tracks):
    """``kalman.fuse_measurements``: information-weighted fusion per track, sums in input order."""
    return fuse_at(track, np.arange(track.shape[0]), z, r, n_tracks)
