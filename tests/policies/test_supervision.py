"""Supervision: operator > expert > AI per drone, for assignment and motion, with source tags."""

import numpy as np

from policies.supervision import (
    NO_TARGET,
    MotionLayers,
    Source,
    Supervisor,
    arbitrate,
    is_human,
    supervised_assignment,
    supervised_motion,
)
from tests.policies.test_kernels import both, same


def test_arbitrate_priority_and_tags():
    n = 4
    ai = (np.full((n, 2), 1.0), np.ones(n, dtype=bool), Source.AI)
    ex = (np.full((n, 2), 2.0), np.array([False, True, True, False]), Source.EXPERT)
    op = (np.full((n, 2), 3.0), np.array([False, False, True, True]), Source.OPERATOR)
    vals, src = arbitrate(op, ai, ex)  # order of the layers does not matter
    assert vals[:, 0].tolist() == [1.0, 2.0, 3.0, 3.0]
    assert src.tolist() == [Source.AI, Source.EXPERT, Source.OPERATOR, Source.OPERATOR]


def test_arbitrate_none_where_nothing_commands():
    vals, src = arbitrate((np.zeros((2, 2)), np.array([True, False]), Source.AI))
    assert src.tolist() == [Source.AI, Source.NONE]


def test_human_sources_route_to_b_h():
    assert is_human(np.array([Source.NONE, Source.AI, Source.EXPERT, Source.OPERATOR])).tolist() == [
        False,
        False,
        True,
        True,
    ]
    assert Source.OPERATOR.is_human and not Source.AI.is_human


def test_operator_assignment_overrides_tactics_and_falls_through_when_track_is_gone():
    sup = Supervisor(3)
    ai = np.array([0, 0, 1])
    ids = np.array([10, 11])
    sup.assign(1, 11)
    rows, src = sup.assignment(ai, ids)
    assert rows.tolist() == [0, 1, 1]
    assert src.tolist() == [Source.AI, Source.OPERATOR, Source.AI]
    rows, src = sup.assignment(ai, np.array([10]))  # track 11 vanished
    assert rows[1] == 0 and src[1] == Source.AI


def test_operator_motion_beats_expert_beats_ai_and_expires():
    sup = Supervisor(3)
    ai = np.zeros((3, 2))
    expert = np.full((3, 2), 0.5)
    sup.move(2, 1.0, 0.25, until_t_s=10.0)
    motion, src = sup.motion(ai, np.ones(3, dtype=bool), expert, np.array([False, True, True]))
    assert src.tolist() == [Source.AI, Source.EXPERT, Source.OPERATOR]
    assert motion[2].tolist() == [1.0, 0.25]
    sup.expire(11.0)
    motion, src = sup.motion(ai, np.ones(3, dtype=bool), expert, np.array([False, True, True]))
    assert src[2] == Source.EXPERT


def test_release_hands_the_drone_back():
    sup = Supervisor(2)
    sup.assign(0, 5)
    sup.move(0, 0.5, 0.0)
    sup.release(0, "motion")
    assert not sup.orders.motion_on[0] and sup.orders.target_id[0] == 5
    sup.release(0)
    assert sup.orders.target_id[0] == NO_TARGET


def test_store_tags_of_the_sources():
    from policies.samples import SOURCE_NAMES

    assert SOURCE_NAMES[Source.OPERATOR] == "operator" and SOURCE_NAMES[Source.EXPERT] == "expert"
    assert SOURCE_NAMES[Source.AI] == "ai" and SOURCE_NAMES[Source.NONE] == "ai"


def test_the_supervisor_gives_arbitrate_s_answer():
    """With no standing order the compiled passes of the supervisor skip the general merge; they
    must give what ``arbitrate`` gives for the same layers, values, dtypes and tags, for any mix of
    present layers (and for -0.0 and NaN values, which a copy keeps)."""
    rng = np.random.default_rng(5)
    for n in (0, 1, 5, 9):
        sup = Supervisor(n)
        for _ in range(30):
            ai_rows = rng.integers(-1, 4, size=n)
            ids = np.arange(10, 14)
            rows, src = sup.assignment(ai_rows, ids)
            ref_rows, ref_src = arbitrate(
                (ai_rows, ai_rows >= 0, Source.AI),
                (np.full(n, -1, dtype=np.int64), np.zeros(n, dtype=bool), Source.OPERATOR),
            )
            assert rows.dtype == ref_rows.dtype and src.dtype == ref_src.dtype
            assert rows.tolist() == ref_rows.tolist() and src.tolist() == ref_src.tolist()
            ai = rng.normal(size=(n, 2))
            ai[rng.random((n, 2)) < 0.1] = -0.0
            ex = rng.normal(size=(n, 2))
            ex[rng.random((n, 2)) < 0.1] = np.nan
            ai_on, ex_on = rng.random(n) < 0.7, rng.random(n) < 0.4
            for expert in ((ex, ex_on), (None, None)):
                vals, src = sup.motion(ai, ai_on, *expert)
                layers = [(ai, ai_on, Source.AI), (sup.orders.motion, sup.orders.motion_on, Source.OPERATOR)]
                if expert[0] is not None:
                    layers.append((ex, ex_on, Source.EXPERT))
                ref_vals, ref_src = arbitrate(*layers)
                assert vals.dtype == ref_vals.dtype and src.dtype == ref_src.dtype
                assert vals.tobytes() == ref_vals.tobytes() and src.tolist() == ref_src.tolist()
                assert vals is not ai  # a copy: the caller may write into it


def test_the_compiled_supervision_as_its_readable_form():
    """``supervised_assignment`` and ``supervised_motion`` against their readable forms: orders
    for tracks that exist, that do not, repeated track ids (the first row), an order for track
    id -1 beside another order, no tracks; every mix of the motion layers, NaN and -0.0 values."""
    rng = np.random.default_rng(11)
    for _ in range(400):
        n, k = int(rng.integers(0, 8)), int(rng.integers(0, 6))
        track_ids = rng.integers(-1, 8, k).astype(np.int64)
        orders = np.where(rng.random(n) < 0.4, rng.integers(-1, 10, n), -1).astype(np.int64)
        ai_row = rng.integers(-1, max(k, 1), n).astype(np.int64)
        got, want, _, _ = both(supervised_assignment, ai_row, orders, track_ids)
        same(got, want)
        rows, src = want
        for i in range(n):  # what it means
            named = [j for j in range(k) if track_ids[j] == orders[i]] if (orders >= 0).any() else []
            assert (rows[i], src[i]) == (
                (named[0], Source.OPERATOR) if named else (ai_row[i], Source.AI if ai_row[i] >= 0 else Source.NONE)
            )
        values = [rng.normal(size=(n, 2)) for _ in range(3)]
        for v in values:
            v[rng.random((n, 2)) < 0.1] = rng.choice([np.nan, -0.0])
        on = [rng.random(n) < p for p in (0.8, 0.3, 0.3)]
        layers = MotionLayers(
            ai=values[0], ai_on=on[0], expert=values[1], expert_on=on[1], operator=values[2], operator_on=on[2]
        )
        got, want, _, _ = both(supervised_motion, layers)
        same(got, want)
