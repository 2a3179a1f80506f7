"""Global-nearest-neighbour association of one scan's detections to targets.

Within one scan a detection takes at most one target and a target at most one detection.
Several scans are solved at once: a column is a (scan, target) pair, so the problems of
different scans never share a column. The solution maximises the number of assigned pairs,
then minimises the summed cost ``d^2 + ln det S`` (the negative log-likelihood up to a
constant): a linear sum assignment (``scipy.optimize.linear_sum_assignment``) of the matrix of
costs, ``INFEASIBLE`` where a pair did not gate.

Most pairs are unambiguous (their detection gates one column, the column one detection); they
are assigned directly. So are stars: a detection whose every column is its own takes the
cheapest; a column whose every detection is its own takes the cheapest. The rest is one
rectangular assignment problem (off-cluster entries are infeasible, so it decomposes into the
clusters by itself), or, when it is large, one problem per connected cluster.

The compiled kernels (``estimator/kernels/association.py``) do all of it in one call, with
scipy's shortest augmenting path ported step for step (the same solution, ties included).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from sim_vehicles.compiled import kernel

INFEASIBLE = 1e9
DENSE_LIMIT = 10_000  # entries of one dense problem before splitting into clusters


class Candidates(NamedTuple):
    """An assignment problem: detection ``det[i]`` may take column ``col[i]`` at ``cost[i]``."""

    det: np.ndarray  # (P,) int64
    col: np.ndarray  # (P,) int64
    cost: np.ndarray  # (P,) float


class Limits(NamedTuple):
    """How a problem is solved: the entries of one dense matrix, the cost of a pair that did not gate."""

    dense_limit: int
    infeasible: float


LIMITS = Limits(DENSE_LIMIT, INFEASIBLE)


class Assignment(NamedTuple):
    """The column of each detection (-1: none), the ambiguous pairs and the clusters solved."""

    col_of_det: np.ndarray  # (n_det,) int64
    ambiguous_pairs: int
    clusters: int


@kernel("estimator.kernels.association:min_cost_assignment")
def min_cost_assignment(cost: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``rows, cols`` of the ``min(nr, nc)`` pairs of least summed cost of the finite matrix
    ``cost`` (nr, nc), by row: ``scipy.optimize.linear_sum_assignment``."""
    rows, cols = linear_sum_assignment(cost)
    return rows.astype(np.int64), cols.astype(np.int64)


def _solve_dense(
    det: np.ndarray, col: np.ndarray, cost: np.ndarray, infeasible: float
) -> tuple[np.ndarray, np.ndarray]:
    """The matched detections and columns of the pairs as one dense matrix (the cheapest of repeated pairs)."""
    ur, ri = np.unique(det, return_inverse=True)
    uc, ci = np.unique(col, return_inverse=True)
    m = np.full((ur.size, uc.size), infeasible)
    np.minimum.at(m, (ri, ci), cost)
    a, b = min_cost_assignment(m)
    real = m[a, b] < infeasible
    return ur[a[real]], uc[b[real]]


def _cheapest_per_group(group: np.ndarray, cost: np.ndarray) -> np.ndarray:
    """Index of the cheapest entry of each group (the first of equals)."""
    order = np.lexsort((cost, group))
    g = group[order]
    first = np.ones(g.size, dtype=bool)
    first[1:] = g[1:] != g[:-1]
    return order[first]


@kernel("estimator.kernels.association:assign")
def assign(pairs: Candidates, n_det: int, limits: Limits) -> Assignment:
    """Assign detections to columns: ``col_of_det`` (n_det,) with -1 for none, and how many pairs
    were ambiguous and how many clusters the solver had."""
    det, col, cost = pairs
    out = np.full(n_det, -1, dtype=np.int64)
    if det.size == 0:
        return Assignment(out, 0, 0)
    _, cinv, c_count = np.unique(col, return_inverse=True, return_counts=True)
    n_cand = np.bincount(det, minlength=n_det)  # columns of each detection
    pair_nc, pair_cc = n_cand[det], c_count[cinv]
    trivial = (pair_nc == 1) & (pair_cc == 1)
    out[det[trivial]] = col[trivial]
    amb = ~trivial
    n_amb = int(amb.sum())
    if n_amb == 0:
        return Assignment(out, 0, 0)
    # stars: a detection whose every column is its own; a column whose every detection is its own
    shared_col = np.bincount(det, weights=pair_cc > 1, minlength=n_det)
    shared_det = np.bincount(cinv, weights=pair_nc > 1, minlength=c_count.size)
    det_star = amb & (shared_col[det] == 0)
    col_star = amb & (shared_det[cinv] == 0)
    for star, group in ((det_star, det), (col_star, cinv)):
        i = np.flatnonzero(star)
        j = i[_cheapest_per_group(group[i], cost[i])]
        out[det[j]] = col[j]
    rest = amb & ~det_star & ~col_star
    if not rest.any():
        return Assignment(out, n_amb, 0)
    d, c, w = det[rest], col[rest], cost[rest]
    ur, ri = np.unique(d, return_inverse=True)
    uc, ci = np.unique(c, return_inverse=True)
    if ur.size * uc.size <= limits.dense_limit:
        r_idx, c_idx = _solve_dense(d, c, w, limits.infeasible)
        out[r_idx] = c_idx
        return Assignment(out, n_amb, 1)
    # one problem per cluster: the connected components of the graph of detections and columns
    graph = coo_matrix((np.ones(d.size), (ri, ur.size + ci)), shape=(ur.size + uc.size,) * 2)
    n_comp, labels = connected_components(graph, directed=False)
    lab = labels[ri]
    order = np.argsort(lab, kind="stable")
    bounds = np.searchsorted(lab[order], np.arange(n_comp + 1))
    for k in range(n_comp):
        sel = order[bounds[k] : bounds[k + 1]]
        if sel.size:
            r_idx, c_idx = _solve_dense(d[sel], c[sel], w[sel], limits.infeasible)
            out[r_idx] = c_idx
    return Assignment(out, n_amb, int(n_comp))


@kernel("estimator.kernels.association:assign_rounds")
def assign_rounds(cost: np.ndarray, free: np.ndarray) -> tuple[bool, np.ndarray]:
    """The rows ``free`` of ``cost`` (rows, columns) assigned in rounds, each a
    ``min_cost_assignment`` of the rows still free, until every one has a column: every column
    covered, then doubled up (the tactics' threat assignment). Returns ``ok`` (False, and nothing
    assigned, when a cost of a free row is not finite) and the column of each row (-1 for the
    rows not in ``free``)."""
    out = np.full(cost.shape[0], -1, dtype=np.int64)
    if not np.isfinite(cost[free]).all():
        return False, out
    while free.size:
        rows, cols = min_cost_assignment(cost[free])
        out[free[rows]] = cols
        if rows.size in (free.size, 0):
            break
        keep = np.ones(free.size, dtype=bool)
        keep[rows] = False
        free = free[keep]
    return True, out
