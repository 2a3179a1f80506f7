"""Global-nearest-neighbour association of one scan's detections to targets.

Within one scan a detection takes at most one target and a target at most one detection.
Several scans are solved at once: a column is a (scan, target) pair, so the problems of
different scans never share a column. The solution maximises the number of assigned pairs,
then minimises the summed cost ``d^2 + ln det S`` (the negative log-likelihood up to a
constant), with ``scipy.optimize.linear_sum_assignment``.

Most pairs are unambiguous (their detection gates one column, the column one detection); they
are assigned directly. The rest is one rectangular assignment problem (off-cluster entries are
infeasible, so it decomposes into the clusters by itself), or, when it is large, one problem per
connected cluster.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

INFEASIBLE = 1e9
DENSE_LIMIT = 10_000  # entries of one dense problem before splitting into clusters


def _solve_dense(rows: np.ndarray, cols: np.ndarray, cost: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    ur, ri = np.unique(rows, return_inverse=True)
    uc, ci = np.unique(cols, return_inverse=True)
    m = np.full((ur.size, uc.size), INFEASIBLE)
    np.minimum.at(m, (ri, ci), cost)
    a, b = linear_sum_assignment(m)
    ok = m[a, b] < INFEASIBLE
    return ur[a[ok]], uc[b[ok]]


def _first_per_group(group: np.ndarray, cost: np.ndarray) -> np.ndarray:
    """Index of the cheapest entry of each group."""
    order = np.lexsort((cost, group))
    g = group[order]
    first = np.ones(g.size, dtype=bool)
    first[1:] = g[1:] != g[:-1]
    return order[first]


def assign(det: np.ndarray, col: np.ndarray, cost: np.ndarray, n_det: int) -> tuple[np.ndarray, dict]:
    """Assign detections to columns; returns ``col_of_det`` (n_det,) with -1 for none, and stats.

    Stars are solved without a solver: a detection whose every column is its own takes the
    cheapest; a column whose every detection is its own takes the cheapest.
    """
    out = np.full(n_det, -1, dtype=np.int64)
    stats = {"pairs": int(det.size), "ambiguous_pairs": 0, "clusters": 0}
    if det.size == 0:
        return out, stats
    n_cand = np.bincount(det, minlength=n_det)
    pair_nc = n_cand.take(det)
    if int(col.max()) <= 64 * max(det.size, 1024):
        c_count = np.bincount(col)
        cinv = col
    else:
        _, cinv, c_count = np.unique(col, return_inverse=True, return_counts=True)
    pair_cc = c_count.take(cinv)
    trivial = (pair_nc == 1) & (pair_cc == 1)
    out[det[trivial]] = col[trivial]
    amb = ~trivial
    if not amb.any():
        return out, stats
    stats["ambiguous_pairs"] = int(amb.sum())
    # stars: a detection whose every column is its own; a column whose every detection is its own
    shared_col = np.bincount(det, weights=(pair_cc > 1), minlength=n_det)
    shared_det = np.bincount(cinv, weights=(pair_nc > 1), minlength=c_count.size)
    det_star = amb & (shared_col.take(det) == 0)
    col_star = amb & (shared_det.take(cinv) == 0)
    if det_star.any():
        i = np.flatnonzero(det_star)
        j = i[_first_per_group(det[i], cost[i])]
        out[det[j]] = col[j]
    if col_star.any():
        i = np.flatnonzero(col_star)
        j = i[_first_per_group(cinv[i], cost[i])]
        out[det[j]] = col[j]
    rest = amb & ~det_star & ~col_star
    if not rest.any():
        return out, stats
    d, c, w = det[rest], col[rest], cost[rest]
    nr, nc = np.unique(d).size, np.unique(c).size
    if nr * nc <= DENSE_LIMIT:
        r_idx, c_idx = _solve_dense(d, c, w)
        out[r_idx] = c_idx
        stats["clusters"] = 1
        return out, stats
    ur, ri = np.unique(d, return_inverse=True)
    uc, ci = np.unique(c, return_inverse=True)
    g = coo_matrix((np.ones(d.size), (ri, ur.size + ci)), shape=(ur.size + uc.size,) * 2)
    n_comp, labels = connected_components(g, directed=False)
    lab = labels[ri]
    order = np.argsort(lab, kind="stable")
    bounds = np.searchsorted(lab[order], np.arange(n_comp + 1))
    stats["clusters"] = int(n_comp)
    for k in range(n_comp):
        sel = order[bounds[k] : bounds[k + 1]]
        if sel.size == 0:
            continue
        r_idx, c_idx = _solve_dense(d[sel], c[sel], w[sel])
        out[r_idx] = c_idx
    return out, stats
