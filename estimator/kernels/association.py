"""Compiled ``estimator.association``: global-nearest-neighbour assignment.

``assign`` does what the readable form does in one call: the pre-solve (unambiguous pairs and
stars, ``_presolve``), then what is left as one dense problem (at most ``dense_limit`` entries)
or one per connected cluster, each solved by ``min_cost_assignment``: scipy's
``linear_sum_assignment`` (the shortest augmenting path of Crouse 2016, as scipy implements it)
step for step, so the same solution, ties included. ``assign_rounds`` is the tactics' threat
assignment over it.
"""

from __future__ import annotations

import numpy as np

from estimator.association import Assignment
from estimator.kernels.base import I64, by_label, compact, components, jit, union


@jit
def _presolve(det, col, cinv, n_col, cost, n_det):
    """The association's easy part (see ``association.assign``): unambiguous pairs and stars.
    ``cinv`` (values ``0..n_col-1``) labels the columns ``col``.

    Returns ``col_of_det`` (n_det,) with -1 where not (yet) assigned, the mask of pairs left
    for the solver, and the number of ambiguous pairs."""
    out = np.full(n_det, -1, dtype=I64)
    n_p = det.shape[0]
    rest = np.zeros(n_p, dtype=np.bool_)
    if n_p == 0:
        return out, rest, 0
    # the per-column arrays (the column space is large: scans x targets) are initialised at the
    # pairs' columns only
    n_cand = np.zeros(n_det, dtype=I64)
    c_count = np.empty(n_col, dtype=I64)
    shared_det = np.empty(n_col, dtype=I64)  # pairs of a column whose detection has other columns
    best_c = np.empty(n_col, dtype=I64)  # cheapest pair of each star column
    for i in range(n_p):
        c_count[cinv[i]] = shared_det[cinv[i]] = 0
        best_c[cinv[i]] = -1
    for i in range(n_p):
        n_cand[det[i]] += 1
        c_count[cinv[i]] += 1
    shared_col = np.zeros(n_det, dtype=I64)  # pairs of a detection whose column others share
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
    best_d = np.full(n_det, -1, dtype=I64)  # cheapest pair of each star detection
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


@jit
def _rest_problem(det, cinv, cost, rest, n_det, n_col):
    """The pairs ``rest`` (a mask) that the pre-solve left: distinct detections and column labels
    (ascending), each pair's row and column in them, and the pairs' costs."""
    n = 0
    for i in range(rest.shape[0]):
        if rest[i]:
            n += 1
    d = np.empty(n, dtype=I64)
    c = np.empty(n, dtype=I64)
    w = np.empty(n)
    j = 0
    for i in range(rest.shape[0]):
        if rest[i]:
            d[j], c[j], w[j] = det[i], cinv[i], cost[i]
            j += 1
    ur, ri = compact(d, n_det)
    uc, ci = compact(c, n_col)
    return ur, ri, uc, ci, w


@jit
def min_cost_assignment(cost):
    """``association.min_cost_assignment``: ``rows, cols`` of the ``min(nr, nc)`` pairs of the
    dense ``(nr, nc)`` matrix ``cost``, by row. scipy's ``linear_sum_assignment`` (the shortest augmenting path of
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
        return np.zeros(0, dtype=I64), np.zeros(0, dtype=I64)
    u = np.zeros(nr)
    v = np.zeros(nc)
    spc = np.empty(nc)
    path = np.full(nc, -1, dtype=I64)
    col4row = np.full(nr, -1, dtype=I64)
    row4col = np.full(nc, -1, dtype=I64)
    sr = np.zeros(nr, dtype=np.bool_)
    sc = np.zeros(nc, dtype=np.bool_)
    remaining = np.empty(nc, dtype=I64)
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
                return np.zeros(0, dtype=I64), np.zeros(0, dtype=I64)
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


@jit
def assign_rounds(cost, free):
    """``association.assign_rounds``: the rows ``free`` of ``cost`` assigned in rounds, each
    ``min_cost_assignment`` of the rows still free, until every one has a column. Returns ``ok``
    (False, nothing assigned, when a cost is not finite) and the column of each row of ``cost``
    (-1 for the rows not in ``free``)."""
    out = np.full(cost.shape[0], -1, dtype=I64)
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
        rows, cols = min_cost_assignment(sub)
        for q in range(rows.shape[0]):
            out[f[rows[q]]] = cols[q]
        if rows.shape[0] == f.shape[0] or rows.shape[0] == 0:
            break
        keep = np.ones(f.shape[0], dtype=np.bool_)
        for q in range(rows.shape[0]):
            keep[rows[q]] = False
        f = f[keep]
    return True, out


@jit
def _fill_min(m, ri, ci, cost):
    """``m[ri, ci] = min(m[ri, ci], cost)`` pair by pair (``np.minimum.at``)."""
    for i in range(ri.shape[0]):
        m[ri[i], ci[i]] = min(m[ri[i], ci[i]], cost[i])


@jit
def _solve_dense(ri, ci, w, nr, nc, infeasible):
    """Rows and columns (labels ``0..nr-1``, ``0..nc-1``) of the min-cost matching of the pairs
    ``(ri, ci)`` of costs ``w``: a dense matrix (``infeasible`` off the pairs; the cheapest of
    repeated pairs), ``min_cost_assignment``, the pairs that are real."""
    m = np.full((nr, nc), infeasible)
    _fill_min(m, ri, ci, w)
    a, b = min_cost_assignment(m)
    n = 0
    for q in range(a.shape[0]):
        if m[a[q], b[q]] < infeasible:
            a[n], b[n] = a[q], b[q]
            n += 1
    return a[:n], b[:n]


@jit
def _assign_labelled(det, col, cinv, n_col, cost, n_det, dense_limit, infeasible):
    """``assign`` of labelled columns: the pre-solve, then what is left as one dense problem
    (at most ``dense_limit`` entries) or one per connected cluster. ``cinv`` (values
    ``0..n_col-1``) labels the columns ``col``. Returns ``col_of_det`` (-1: none), the number
    of ambiguous pairs and of clusters solved."""
    out, rest, n_amb = _presolve(det, col, cinv, n_col, cost, n_det)
    if n_amb == 0:
        return out, n_amb, 0
    n_rest = 0
    for q in range(rest.shape[0]):
        if rest[q]:
            n_rest += 1
    if n_rest == 0:
        return out, n_amb, 0
    ur, ri, uc, ci, w = _rest_problem(det, cinv, cost, rest, n_det, n_col)
    col_of = np.empty(n_col, dtype=I64)  # a label's column, at the labels of the pairs only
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
        union(parent, ri[q], nr + ci[q])
    comp, n_comp = components(parent)
    lab = np.empty(ri.shape[0], dtype=I64)
    for q in range(ri.shape[0]):
        lab[q] = comp[ri[q]]
    order, first = by_label(lab, n_comp)
    for k in range(n_comp):
        sel = order[first[k] : first[k + 1]]
        if sel.size == 0:
            continue
        rows_k, rinv = compact(ri[sel], nr)
        cols_k, cinv_k = compact(ci[sel], nc)
        a, b = _solve_dense(rinv, cinv_k, w[sel], rows_k.shape[0], cols_k.shape[0], infeasible)
        for q in range(a.shape[0]):
            out[ur[rows_k[a[q]]]] = col_of[uc[cols_k[b[q]]]]
    return out, n_amb, n_comp


@jit
def _labels_fit(hi, n):
    """For ``n`` pairs whose largest column is ``hi``: the columns can serve as their own labels
    (the per-column arrays, ``hi + 1`` entries, stay within 64 per pair)."""
    return hi <= 64 * max(n, 1024)


@jit
def _column_labels(col):
    """Labels ``0..n_col-1`` of the columns ``col``, for the per-column arrays, and ``n_col``: the
    columns themselves unless they are sparse (``_labels_fit``), then their ranks among the
    distinct columns (``np.unique``'s inverse)."""
    hi = 0
    for q in range(col.shape[0]):
        if col[q] > hi:
            hi = col[q]
    if _labels_fit(hi, col.shape[0]):
        return col, hi + 1
    order = np.argsort(col, kind="mergesort")
    label = np.empty(col.shape[0], dtype=I64)
    n = -1
    for q in range(order.shape[0]):
        if q == 0 or col[order[q]] != col[order[q - 1]]:
            n += 1
        label[order[q]] = n
    return label, n + 1


@jit
def assign(pairs, n_det, limits):
    """``association.assign``: the column of each detection (-1: none), the number of ambiguous
    pairs and of clusters solved."""
    labels, n_col = _column_labels(pairs.col)
    out, n_amb, n_clusters = _assign_labelled(
        pairs.det, pairs.col, labels, n_col, pairs.cost, n_det, limits.dense_limit, limits.infeasible
    )
    return Assignment(out, n_amb, n_clusters)
