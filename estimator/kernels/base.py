"""What the compiled kernels share: the compiler's settings and a few small helpers.

``jit`` compiles with numba, caches the machine code on disk beside the source (``__pycache__``),
and keeps numpy's error model (a division by zero gives inf or NaN, never an exception); no
``fastmath``: no reassociation, no fused multiply-add, so that a loop gives the numbers of the
readable form it replaces, operation for operation.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

I64 = np.int64
jit = njit(cache=True, error_model="numpy")


@jit
def grow(a, n):
    """``a`` copied into an array of at least ``n + 16`` (and twice its) entries: room to append."""
    out = np.empty(max(2 * a.shape[0], n + 16), dtype=a.dtype)
    out[: a.shape[0]] = a
    return out


@jit
def grid(tgt, cell):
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
        return np.zeros(0, dtype=I64), np.zeros(2, dtype=I64), 0.0, 0.0, 1.0, 1, 1
    if not (cell > 0 and math.isfinite(cell)):
        cell = max(x1 - x0, y1 - y0, 1.0)
    limit = 16 * n + 64
    while True:
        ncx, ncy = int((x1 - x0) / cell) + 1, int((y1 - y0) / cell) + 1
        if ncx * ncy <= limit:
            break
        cell *= 1.5
    inv = 1.0 / cell
    cell_of = np.full(n, -1, dtype=I64)
    start = np.zeros(ncx * ncy + 1, dtype=I64)
    for k in range(n):
        x, y = tgt[k, 0], tgt[k, 1]
        if math.isfinite(x) and math.isfinite(y):
            c = min(int((y - y0) * inv), ncy - 1) * ncx + min(int((x - x0) * inv), ncx - 1)
            cell_of[k] = c
            start[c + 1] += 1
    for c in range(ncx * ncy):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    order = np.empty(start[ncx * ncy], dtype=I64)
    for k in range(n):
        c = cell_of[k]
        if c >= 0:
            order[fill[c]] = k
            fill[c] += 1
    return order, start, x0, y0, inv, ncx, ncy


@jit
def span(v, r, v0, inv, nc):
    """The cells ``lo..hi`` (inclusive, clipped) that ``[v - r, v + r]`` touches; ``lo > hi``
    for none. A margin keeps rounding from dropping a cell on the boundary."""
    if not math.isfinite(r):
        return 0, nc - 1
    m = r * (1.0 + 1e-9) + 1e-9
    a, b = (v - m - v0) * inv, (v + m - v0) * inv
    if not (b >= 0 and a < nc):
        return 1, 0
    return (0 if a < 0 else int(a)), (nc - 1 if b >= nc - 1 else int(b))


@jit
def mahalanobis2(a, b, s0, s1, s2, det):
    """``y^T S^-1 y`` of ``y = (a, b)``, ``S = [[s0, s1], [s1, s2]]`` of determinant ``det``
    (the expression of ``gating.mahalanobis2``, term for term)."""
    return (a**2 * s2 - 2.0 * a * b * s1 + b**2 * s0) / det


@jit
def max_eig(a, b, c):
    """Largest eigenvalue of ``[[a, b], [b, c]]`` (``gating.max_eig``)."""
    return 0.5 * (a + c) + math.hypot(0.5 * (a - c), b)


@jit
def pos_var(p, i):
    """Largest eigenvalue of the position block of ``p[i]``."""
    return max_eig(p[i, 0, 0], p[i, 0, 1], p[i, 1, 1])


@jit
def compact(vals, n_max):
    """Distinct values (ascending) of ``vals`` (each in ``0..n_max-1``) and each one's index among
    them. Touches only the entries of ``vals`` in its ``n_max`` scratch (no O(n_max) pass)."""
    label = np.empty(n_max, dtype=I64)
    for v in vals:
        label[v] = -1
    uniq = np.empty(vals.shape[0], dtype=I64)
    n = 0
    for v in vals:
        if label[v] == -1:
            label[v] = 0
            uniq[n] = v
            n += 1
    uniq = np.sort(uniq[:n])
    for j in range(n):
        label[uniq[j]] = j
    inv = np.empty(vals.shape[0], dtype=I64)
    for i in range(vals.shape[0]):
        inv[i] = label[vals[i]]
    return uniq, inv


@jit
def root(parent, v):
    while parent[v] != v:
        parent[v] = parent[parent[v]]
        v = parent[v]
    return v


@jit
def union(parent, i, j):
    """Join the sets of ``i`` and ``j`` (a set's root is its smallest member); False if one already."""
    ri, rj = root(parent, i), root(parent, j)
    if ri == rj:
        return False
    parent[max(ri, rj)] = min(ri, rj)
    return True


@jit
def components(parent):
    """The sets of ``parent`` numbered by their smallest member: label of every node, and count."""
    n = parent.shape[0]
    label = np.empty(n, dtype=I64)
    n_comp = 0
    for v in range(n):
        r = root(parent, v)  # <= v: its label is known
        if r == v:
            label[v] = n_comp
            n_comp += 1
        else:
            label[v] = label[r]
    return label, n_comp


@jit
def by_label(label, n_labels):
    """Indices grouped by label: ``order[first[k]:first[k + 1]]`` are those of label ``k``, ascending."""
    order = np.argsort(label, kind="mergesort")
    first = np.zeros(n_labels + 1, dtype=I64)
    for q in range(label.shape[0]):
        first[label[q] + 1] += 1
    for k in range(n_labels):
        first[k + 1] += first[k]
    return order, first
