"""Compiled ``estimator.initiator``: new tracks from the leftover detections, in one pass (the pair
search, union-find clusters, the split of clusters with two detections of one scan, the fusion)."""

from __future__ import annotations

import math

import numpy as np

from estimator.kernels.base import I64, by_label, compact, components, jit, mahalanobis2, max_eig, union
from estimator.kernels.gating import strip_pairs
from estimator.kernels.kalman import fuse_at


@jit
def births(leftover, scan, gate_chi2):
    """``initiator.births``: the new tracks' fused positions (B, 2) and covariances (B, 3) from
    the detections ``leftover`` (their scans ``scan``), and each detection's birth index (-1: it
    waits). The pairs come from ``strip_pairs`` with the bound ``sqrt(gate (lam_i + max lam))``;
    the clusters are joined by union-find, numbered by their first detection."""
    pos, cov = leftover.pos_m, leftover.cov
    n = pos.shape[0]
    member = np.full(n, -1, dtype=I64)
    if n == 0:
        return np.zeros((0, 2)), np.zeros((0, 3)), member
    lam = np.empty(n)
    lam_max = -np.inf
    for i in range(n):
        lam[i] = max_eig(cov[i, 0], cov[i, 1], cov[i, 2])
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
        if mahalanobis2(pos[i, 0] - pos[j, 0], pos[i, 1] - pos[j, 1], s0, s1, s2, s0 * s2 - s1 * s1) <= gate_chi2:
            union(parent, i, j)
            edges += 1
    labels = np.arange(n)
    n_comp = n
    if edges:
        labels, n_comp = components(parent)
        # clusters with two detections of one scan: in label order, by member order
        by_comp, first = by_label(labels, n_comp)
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
    used = np.empty(n_used, dtype=I64)
    lab = np.empty(n_used, dtype=I64)
    j = 0
    for v in range(n):
        if labels[v] >= 0:
            used[j], lab[j] = v, labels[v]
            j += 1
    ulab, inv = compact(lab, n_comp)
    z, r, _ = fuse_at(inv, used, pos, cov, ulab.shape[0])
    for j in range(n_used):
        member[used[j]] = inv[j]
    return z, r, member
