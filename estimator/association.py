"""Global-nearest-neighbour association of one scan's detections to targets.

Within one scan a detection takes at most one target and a target at most one detection.
Several scans are solved at once: a column is a (scan, target) pair, so the problems of
different scans never share a column. The solution maximises the number of assigned pairs,
then minimises the summed cost ``d^2 + ln det S`` (the negative log-likelihood up to a
constant), as ``scipy.optimize.linear_sum_assignment`` solves it.

Most pairs are unambiguous (their detection gates one column, the column one detection); they
are assigned directly, and so are stars (``kernels.presolve``). The rest is one rectangular
assignment problem (off-cluster entries are infeasible, so it decomposes into the clusters by
itself), or, when it is large, one problem per connected cluster, each solved by ``kernels.lsap``:
scipy's ``linear_sum_assignment`` algorithm step for step (a test checks they agree), compiled
with the rest of the association into one call (``kernels.assign_pairs``).
"""

from __future__ import annotations

import numpy as np

from estimator import kernels

INFEASIBLE = 1e9
DENSE_LIMIT = 10_000  # entries of one dense problem before splitting into clusters


def assign(det: np.ndarray, col: np.ndarray, cost: np.ndarray, n_det: int) -> tuple[np.ndarray, dict]:
    """Assign detections to columns; returns ``col_of_det`` (n_det,) with -1 for none, and stats.

    Stars are solved without a solver: a detection whose every column is its own takes the
    cheapest; a column whose every detection is its own takes the cheapest.
    """
    det = np.ascontiguousarray(det, dtype=np.int64)
    col = np.ascontiguousarray(col, dtype=np.int64)
    cost = np.ascontiguousarray(cost, dtype=float)
    hi = int(col.max()) if col.size else 0
    if kernels.labels_fit(hi, col.size):
        cinv, n_col = col, hi + 1
    else:  # sparse column labels: number them
        col_of_label, cinv = np.unique(col, return_inverse=True)
        cinv, n_col = np.ascontiguousarray(cinv, dtype=np.int64), col_of_label.size
    out, n_amb, n_clusters = kernels.assign_pairs(det, col, cinv, n_col, cost, int(n_det), DENSE_LIMIT, INFEASIBLE)
    return out, {"pairs": int(det.size), "ambiguous_pairs": int(n_amb), "clusters": int(n_clusters)}
