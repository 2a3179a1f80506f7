"""Global-nearest-neighbour association of one scan's detections to targets.

Within one scan a detection takes at most one target and a target at most one detection.
Several scans are solved at once: a column is a (scan, target) pair, so the problems of
different scans never share a column. The solution maximises the number of assigned pairs,
then minimises the summed cost ``d^2 + ln det S`` (the negative log-likelihood up to a
constant), with ``scipy.optimize.linear_sum_assignment``.

Most pairs are unambiguous (their detection gates one column, the column one detection); they
are assigned directly, and so are stars (a compiled loop, ``kernels.presolve``). The rest is one rectangular assignment problem (off-cluster entries are
infeasible, so it decomposes into the clusters by itself), or, when it is large, one problem per
connected cluster.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from estimator import kernels

INFEASIBLE = 1e9
DENSE_LIMIT = 10_000  # entries of one dense problem before splitting into clusters


def _solve_dense(ri: np.ndarray, ci: np.ndarray, cost: np.ndarray, nr: int, nc: int) -> tuple[np.ndarray, np.ndarray]:
    """Rows and columns (labels ``0..nr-1``, ``0..nc-1``) of the min-cost matching of the pairs."""
    m = np.full((nr, nc), INFEASIBLE)
    kernels.fill_min(m, ri, ci, cost)
    a, b = linear_sum_assignment(m)
    ok = m[a, b] < INFEASIBLE
    return a[ok], b[ok]


def assign(det: np.ndarray, col: np.ndarray, cost: np.ndarray, n_det: int) -> tuple[np.ndarray, dict]:
    """Assign detections to columns; returns ``col_of_det`` (n_det,) with -1 for none, and stats.

    Stars are solved without a solver: a detection whose every column is its own takes the
    cheapest; a column whose every detection is its own takes the cheapest.
    """
    det = np.ascontiguousarray(det, dtype=np.int64)
    col = np.ascontiguousarray(col, dtype=np.int64)
    cost = np.ascontiguousarray(cost, dtype=float)
    hi = int(col.max()) if col.size else 0
    if hi <= 64 * max(col.size, 1024):
        cinv, n_col, col_of_label = col, hi + 1, None
    else:
        col_of_label, cinv = np.unique(col, return_inverse=True)
        cinv, n_col = np.ascontiguousarray(cinv, dtype=np.int64), col_of_label.size
    out, rest, n_amb = kernels.presolve(det, col, cinv, n_col, cost, int(n_det))
    stats = {"pairs": int(det.size), "ambiguous_pairs": int(n_amb), "clusters": 0}
    if not rest.any():
        return out, stats
    ur, ri, uc, ci, w = kernels.rest_problem(det, cinv, cost, rest, int(n_det), n_col)
    if col_of_label is not None:
        uc = col_of_label[uc]
    if ur.size * uc.size <= DENSE_LIMIT:
        a, b = _solve_dense(ri, ci, w, ur.size, uc.size)
        out[ur[a]] = uc[b]
        stats["clusters"] = 1
        return out, stats
    g = coo_matrix((np.ones(ri.size), (ri, ur.size + ci)), shape=(ur.size + uc.size,) * 2)
    n_comp, labels = connected_components(g, directed=False)
    lab = labels[ri]
    order = np.argsort(lab, kind="stable")
    bounds = np.searchsorted(lab[order], np.arange(n_comp + 1))
    stats["clusters"] = int(n_comp)
    for k in range(n_comp):
        sel = order[bounds[k] : bounds[k + 1]]
        if sel.size == 0:
            continue
        rows_k, rinv = np.unique(ri[sel], return_inverse=True)
        cols_k, cinv_k = np.unique(ci[sel], return_inverse=True)
        a, b = _solve_dense(rinv, cinv_k, w[sel], rows_k.size, cols_k.size)
        out[ur[rows_k[a]]] = uc[cols_k[b]]
    return out, stats
