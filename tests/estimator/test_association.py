"""Gating and global-nearest-neighbour association agree with a brute-force solution (whichever
form runs: the compiled kernels, or the readable ones under ``CUAS_KERNELS=0``), and the compiled
solver and rounds with scipy's."""

from __future__ import annotations

import itertools

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linear_sum_assignment

from estimator.association import (
    DENSE_LIMIT,
    INFEASIBLE,
    LIMITS,
    Candidates,
    assign,
    assign_rounds,
    min_cost_assignment,
)
from estimator.gating import gate, strip_pairs
from estimator.types import Gaussians


def _assign(det, col, cost, n_det):
    """``assign`` of plain index and cost arrays: the column of each detection, and the assignment."""
    pairs = Candidates(np.asarray(det, dtype=np.int64), np.asarray(col, dtype=np.int64), np.asarray(cost, dtype=float))
    a = assign(pairs, n_det, LIMITS)
    return a.col_of_det, a


@settings(max_examples=100, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), k=st.integers(0, 40), t=st.integers(0, 15), r=st.floats(1.0, 500.0))
def test_strip_pairs_equals_brute_force(seed, k, t, r):
    rng = np.random.default_rng(seed)
    a = rng.uniform(0, 1000, (k, 2))
    b = rng.uniform(0, 1000, (t, 2))
    d, j = strip_pairs(a, b, np.full(k, r))
    got = set(zip(d.tolist(), j.tolist()))
    want = {(i, m) for i in range(k) for m in range(t) if np.all(np.abs(a[i] - b[m]) <= r)}
    assert got == want


def test_gate_keeps_exactly_the_pairs_inside_the_mahalanobis_gate():
    rng = np.random.default_rng(4)
    det = rng.uniform(0, 200, (30, 2))
    tgt = rng.uniform(0, 200, (10, 2))
    dcov = np.tile([25.0, 5.0, 16.0], (30, 1))
    tcov = np.tile([9.0, -2.0, 4.0], (10, 1))
    d, t, d2, _ = gate(Gaussians(det, dcov), Gaussians(tgt, tcov), 9.0)
    s = np.array([[34.0, 3.0], [3.0, 20.0]])
    si = np.linalg.inv(s)
    want = {(i, m) for i in range(30) for m in range(10) if (det[i] - tgt[m]) @ si @ (det[i] - tgt[m]) <= 9.0}
    assert set(zip(d.tolist(), t.tolist())) == want


@settings(max_examples=150, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    k=st.integers(0, 60),
    t=st.integers(0, 30),
    extent=st.floats(1.0, 3000.0),
    spread=st.floats(0.5, 1000.0),
    gate_chi2=st.floats(1.0, 30.0),
)
def test_gate_equals_brute_force_for_any_spread_and_crowding(seed, k, t, extent, spread, gate_chi2):
    """Crowded scenes (every detection in every box: the output arrays must grow) and sparse
    ones, target spreads across the search groups, elongated covariances."""
    rng = np.random.default_rng(seed)
    det = rng.uniform(0, extent, (k, 2))
    tgt = rng.uniform(0, extent, (t, 2))

    def covs(n):
        a = rng.uniform(0.1, spread, n)
        c = rng.uniform(0.1, spread, n)
        b = rng.uniform(-0.9, 0.9, n) * np.sqrt(a * c)
        return np.stack((a, b, c), axis=1)

    dcov, tcov = covs(k), covs(t)
    d, j, d2, logdet = gate(Gaussians(det, dcov), Gaussians(tgt, tcov), gate_chi2)
    want = {}
    for i in range(k):
        for m in range(t):
            s = np.array(
                [[dcov[i, 0] + tcov[m, 0], dcov[i, 1] + tcov[m, 1]], [dcov[i, 1] + tcov[m, 1], dcov[i, 2] + tcov[m, 2]]]
            )
            y = det[i] - tgt[m]
            v = y @ np.linalg.solve(s, y)
            if v <= gate_chi2 * (1 - 1e-9):
                want[(i, m)] = (v, np.log(np.linalg.det(s)))
            elif v <= gate_chi2 * (1 + 1e-9):
                want[(i, m)] = None  # on the boundary: either answer
    got = {(a, b): (x, y) for a, b, x, y in zip(d.tolist(), j.tolist(), d2.tolist(), logdet.tolist())}
    assert len(got) == d.size  # no pair twice
    assert {p for p, v in want.items() if v is not None} <= set(got) <= set(want)
    for p, (x, y) in got.items():
        if want[p] is not None:
            np.testing.assert_allclose((x, y), want[p], rtol=1e-7, atol=1e-9)


def _brute(det, col, cost, n_det):
    """Max-cardinality then min-cost matching by enumeration (tiny problems only)."""
    pairs = list(zip(det.tolist(), col.tolist(), cost.tolist()))
    best = (0, 0.0, {})
    for r in range(len(pairs), 0, -1):
        for sub in itertools.combinations(pairs, r):
            ds = [p[0] for p in sub]
            cs = [p[1] for p in sub]
            if len(set(ds)) < r or len(set(cs)) < r:
                continue
            c = sum(p[2] for p in sub)
            if r > best[0] or (r == best[0] and c < best[1] - 1e-12):
                best = (r, c, {p[0]: p[1] for p in sub})
        if best[0] == r:
            break
    return best


@settings(max_examples=150, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n_det=st.integers(1, 6), n_col=st.integers(1, 5), density=st.floats(0.1, 0.9))
def test_assignment_matches_brute_force(seed, n_det, n_col, density):
    rng = np.random.default_rng(seed)
    mask = rng.random((n_det, n_col)) < density
    det, col = np.nonzero(mask)
    if det.size > 10:
        det, col = det[:10], col[:10]
    cost = rng.uniform(0, 10, det.size)
    out, _ = _assign(det, col, cost, n_det)
    n, c, _ = _brute(det, col, cost, n_det)
    got = [(d, out[d]) for d in range(n_det) if out[d] >= 0]
    assert len(got) == n
    lookup = {(a, b): w for a, b, w in zip(det.tolist(), col.tolist(), cost.tolist())}
    assert len({b for _, b in got}) == len(got)
    assert abs(sum(lookup[g] for g in got) - c) < 1e-9


def test_two_crossing_targets_are_not_swapped():
    # detections 0, 1 and columns 0, 1: the crossed assignment costs more
    det = np.array([0, 0, 1, 1])
    col = np.array([0, 1, 0, 1])
    cost = np.array([1.0, 4.0, 4.0, 1.0])
    out, _ = _assign(det, col, cost, 2)
    assert out.tolist() == [0, 1]


def test_one_detection_wanted_by_two_columns_goes_to_the_cheaper():
    out, _ = _assign([0, 0], [3, 7], [5.0, 2.0], 1)
    assert out.tolist() == [7]


def test_max_cardinality_before_cost():
    # det 0 prefers column 0, but only det 0 can take column 1: both must be assigned
    det = np.array([0, 0, 1])
    col = np.array([0, 1, 0])
    cost = np.array([0.1, 9.0, 5.0])
    out, _ = _assign(det, col, cost, 2)
    assert out.tolist() == [1, 0]


@settings(max_examples=200, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    nr=st.integers(1, 9),
    nc=st.integers(1, 9),
    ties=st.booleans(),
    repeats=st.booleans(),
    offset=st.sampled_from([0.0, -9278.50865323, -5.3, 1234.5]),
    holes=st.floats(0.0, 0.7),
)
def test_the_compiled_solver_gives_scipys_solution(seed, nr, nc, ties, repeats, offset, holes):
    """``min_cost_assignment``'s kernel takes the same steps as scipy's shortest augmenting path
    (its reference): the same solution, ties included (integer ties, and identical rows of
    non-integer and negative costs, whose rounding decides them)."""
    rng = np.random.default_rng(seed)
    m = rng.uniform(0, 10, (nr, nc))
    if ties:
        m = np.round(m)
    if repeats:
        m = m[rng.integers(0, max(1, nr // 2), size=nr)]
    m = m + offset
    m[rng.random((nr, nc)) < holes] = INFEASIBLE
    a, b = linear_sum_assignment(m)
    c, d = min_cost_assignment.compiled()(m)
    assert a.tolist() == c.tolist() and b.tolist() == d.tolist()


def _rounds_by_scipy(cost, free):
    """The threat assignment's rounds as ``policies.tactics.threat`` wrote them with scipy."""
    out = np.full(cost.shape[0], -1, dtype=np.int64)
    while free.size:
        rows, cols = linear_sum_assignment(cost[free])
        out[free[rows]] = cols
        if rows.size == free.size:
            break
        keep = np.ones(free.size, dtype=bool)
        keep[rows] = False
        free = free[keep]
    return out


@settings(max_examples=200, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    nr=st.integers(1, 12),
    nc=st.integers(1, 6),
    ties=st.booleans(),
    repeats=st.booleans(),
    frac_free=st.floats(0.0, 1.0),
)
def test_the_compiled_rounds_are_scipys_rounds(seed, nr, nc, ties, repeats, frac_free):
    """``assign_rounds`` (both forms): more rows than columns take several rounds; ties and
    identical rows decided as scipy decides them; a cost that is not finite in a free row refuses
    the lot (its caller then asks scipy), and one in a row that is not free is never read."""
    rng = np.random.default_rng(seed)
    m = rng.uniform(0, 10, (nr, nc)) * 10.0 ** rng.integers(0, 5)
    if ties:
        m = np.round(m)
    if repeats:
        m = m[rng.integers(0, max(1, nr // 2), size=nr)]
    free = np.flatnonzero(rng.random(nr) < frac_free)
    blocked = np.setdiff1d(np.arange(nr), free)
    if blocked.size:
        m[blocked[0], rng.integers(0, nc)] = rng.choice([np.nan, np.inf])
    for rounds in (assign_rounds.reference, assign_rounds.compiled()):
        ok, got = rounds(m, free)
        assert ok and got.tolist() == _rounds_by_scipy(m, free).tolist()
    if free.size:
        m[free[-1], rng.integers(0, nc)] = rng.choice([np.nan, np.inf, -np.inf])
        for rounds in (assign_rounds.reference, assign_rounds.compiled()):
            ok, got = rounds(m, free)
            assert not ok and (got == -1).all()


def test_a_problem_too_large_for_one_matrix_is_solved_cluster_by_cluster():
    """Many dense clusters (more than DENSE_LIMIT entries together): the same matching as one
    dense solve of the whole problem."""
    rng = np.random.default_rng(3)
    det, col, k0, c0 = [], [], 0, 0
    for _ in range(40):  # 40 clusters of 4 detections x 4 columns, every pair gated
        for i in range(4):
            for j in range(4):
                det.append(k0 + i)
                col.append(c0 + j)
        k0, c0 = k0 + 4, c0 + 4
    det, col = np.array(det), np.array(col)
    cost = rng.uniform(0, 10, det.size)
    assert (k0 * c0) > DENSE_LIMIT
    out, stats = _assign(det, col, cost, k0)
    assert stats.clusters == 40
    m = np.full((k0, c0), INFEASIBLE)
    m[det, col] = cost
    a, b = linear_sum_assignment(m)
    assert out.tolist() == b[np.argsort(a)].tolist()
