"""Supervision: operator > expert > AI per drone, for assignment and motion, with source tags."""

import numpy as np

from policies.supervision import NO_TARGET, Source, Supervisor, arbitrate, is_human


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
    assert is_human(np.array([Source.NONE, Source.AI, Source.EXPERT, Source.OPERATOR])).tolist() == [False, False, True, True]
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


def test_without_operator_orders_the_short_paths_give_arbitrate_s_answer():
    """With no standing order the supervisor skips the general merge; it must give what
    ``arbitrate`` gives for the same layers, values, dtypes and tags, for any mix of present
    layers (and for -0.0 and NaN values, which a copy keeps)."""
    rng = np.random.default_rng(5)
    for n in (0, 1, 5, 9):
        sup = Supervisor(n)
        for _ in range(30):
            ai_rows = rng.integers(-1, 4, size=n)
            ids = np.arange(10, 14)
            rows, src = sup.assignment(ai_rows, ids)
            ref_rows, ref_src = arbitrate((ai_rows, ai_rows >= 0, Source.AI),
                                          (np.full(n, -1, dtype=np.int64), np.zeros(n, dtype=bool), Source.OPERATOR))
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
