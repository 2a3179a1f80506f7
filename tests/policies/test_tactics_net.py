"""The learned tactics layer's pair features, scorer and assignment (``policies.tactics_net``)."""

import numpy as np
import pytest
import torch

from policies.tactics import ThreatParams
from policies.tactics_net import (
    N_FEATURES,
    PAIR_FEATURES,
    LearnedTactic,
    PairScorer,
    assign_from_scores,
    load_tactics,
    pair_features,
    save_tactics,
)
from policies.tracks import TrackArrays, TrendWatch
from sim_vehicles.errors import UserError
from sim_vehicles.params import WorldParams

PRM = WorldParams()
AREA = np.asarray(PRM.p_ra_m, dtype=float)
KNOBS = ThreatParams().knobs(PRM.v_sr_max_m_s, PRM.p_ra_m, PRM.r_ra_m)


def _tracks(pos, vel, payload=None, rf=None, std=None, ids=None):
    k = len(pos)
    return TrackArrays(
        ids=np.asarray(ids if ids is not None else np.arange(k) + 10, dtype=np.int64),
        pos_m=np.asarray(pos, dtype=float).reshape(k, 2),
        vel_m_s=np.asarray(vel, dtype=float).reshape(k, 2),
        payload=np.asarray(payload if payload is not None else [-1] * k, dtype=np.int64),
        gcs_controlled=np.asarray(rf if rf is not None else [False] * k, dtype=bool),
        pos_std_m=None if std is None else np.asarray(std, dtype=float),
    )


def test_a_pair_row_is_what_the_station_knows_of_that_drone_and_track():
    """Drone 0 at the area's centre; track 10 1 km east of it flying west at 5 m/s, payload 3, RF
    seen, 50 m RMS, closing 4 m/s over the window; drone 1 already chases it."""
    allies = np.array([AREA, AREA + [0.0, 500.0]])
    tr = _tracks([AREA + [1000.0, 0.0]], [[-5.0, 0.0]], payload=[3], rf=[True], std=[50.0])
    f = pair_features(allies, tr, np.array([-1, 10]), np.array([4.0]), KNOBS)
    assert f.shape == (2, 1, N_FEATURES) and f.dtype == np.float32
    row = dict(zip(PAIR_FEATURES, f[0, 0].tolist(), strict=True))
    tau = 1000.0 / (PRM.v_sr_max_m_s + 5.0)  # head-on: closing at 15 m/s
    tta = (1000.0 - PRM.r_ra_m) / 5.0
    expect = {
        "rel_x": 1.0, "rel_y": 0.0, "vel_x": -0.5, "vel_y": 0.0, "range": 1.0, "intercept": tau / 300.0,
        "area_dist": (1000.0 - PRM.r_ra_m) / 1000.0, "closing": 0.5, "time_to_area": tta / 300.0, "trend": 0.4,
        "payload_0": 0.0, "payload_1": 0.0, "payload_2": 0.0, "payload_3": 1.0, "payload_unknown": 0.0,
        "controlled": 1.0, "chasers": 0.5, "current": 0.0, "quality": 0.5, "ally_area_dist": 0.0,
    }  # fmt: skip
    for k, v in expect.items():
        assert row[k] == pytest.approx(v, rel=1e-5, abs=1e-6), k
    assert f[1, 0, PAIR_FEATURES.index("current")] == 1.0
    assert f[1, 0, PAIR_FEATURES.index("ally_area_dist")] == pytest.approx(0.5)
    far = _tracks([AREA + [9000.0, 0.0]], [[6.0, 0.0]])  # running away, unknown payload: capped, unknown
    g = dict(zip(PAIR_FEATURES, pair_features(allies[:1], far, np.array([-1]), np.zeros(1), KNOBS)[0, 0], strict=True))
    assert g["intercept"] == 3.0 and g["time_to_area"] == 3.0 and g["payload_unknown"] == 1.0


def test_one_network_for_every_team_size_a_pair_scores_the_same_in_5v3_and_50v100():
    rng = np.random.default_rng(0)
    torch.manual_seed(0)
    net = PairScorer()
    big_allies = AREA + rng.uniform(-500, 500, size=(50, 2))
    big = _tracks(AREA + rng.uniform(-2000, 2000, size=(100, 2)), rng.uniform(-6, 6, size=(100, 2)))
    small = big.select(np.arange(100) < 3)
    none = np.full(50, -1, dtype=np.int64)
    fb = pair_features(big_allies, big, none, np.zeros(100), KNOBS)
    fs = pair_features(big_allies[:5], small, none[:5], np.zeros(3), KNOBS)
    with torch.no_grad():
        sb, ss = net(torch.from_numpy(fb)).numpy(), net(torch.from_numpy(fs)).numpy()
    assert sb.shape == (50, 100) and ss.shape == (5, 3)
    # the features of a pair do not depend on the other drones and tracks (but the team's size in 'chasers', 0 here)
    assert np.array_equal(fb[:5, :3], fs) and np.allclose(sb[:5, :3], ss, atol=1e-6)
    rows_b = assign_from_scores(sb.astype(float), np.ones(50, dtype=bool))
    rows_s = assign_from_scores(ss.astype(float), np.ones(5, dtype=bool))
    assert set(rows_b.tolist()) <= set(range(100)) and len(set(rows_b.tolist())) == 50  # 50 drones, 50 tracks
    assert set(rows_s.tolist()) == {0, 1, 2}  # every track covered, then doubled up


def test_the_assignment_maximises_the_total_score_and_skips_drones_not_ok():
    scores = np.array([[5.0, 1.0], [4.0, 0.0], [0.0, 3.0]])
    rows = assign_from_scores(scores, np.ones(3, dtype=bool))
    # round 1 covers both tracks at the best total (5 + 3), round 2 gives drone 1 its best
    assert rows.tolist() == [0, 0, 1]
    assert assign_from_scores(scores, np.array([True, False, True])).tolist() == [0, -1, 1]
    assert assign_from_scores(np.zeros((2, 0)), np.ones(2, dtype=bool)).tolist() == [-1, -1]


def test_the_trend_is_observed_over_the_window():
    w = TrendWatch(AREA, window_s=30.0)
    for t in range(0, 61):
        tr = _tracks([AREA + [2000.0 - 5.0 * t, 0.0], AREA + [-350.0, 0.0]], np.zeros((2, 2)))
        trend = w.update(float(t), tr)
    assert trend == pytest.approx([5.0, 0.0])
    assert w.update(61.0, _tracks([AREA], np.zeros((1, 2)), ids=[99])).tolist() == [0.0]
    assert set(w.history) == {99}


def test_the_learned_tactic_holds_its_assignment_between_decisions_and_reassigns_a_lost_target(tmp_path):
    torch.manual_seed(1)
    net = PairScorer()
    save_tactics(tmp_path / "t.pt", net, {"trials": 0})
    tac = LearnedTactic(load_tactics(tmp_path / "t.pt"), PRM, decide_every=5)
    allies = np.array([AREA, AREA + [100.0, 0.0], AREA + [0.0, 100.0]])
    ok = np.ones(3, dtype=bool)
    tr = _tracks([AREA + [800.0, 0.0], AREA + [-900.0, 300.0]], [[-5.0, 0.0], [4.0, 0.0]])
    decisions = []
    tac.choose = lambda feats, ok_, greedy, pos, tracks: decisions.append(tac.ticks) or greedy
    for _ in range(12):
        rows = tac.assign(allies, ok, tr)
        assert set(rows.tolist()) == {0, 1}  # both tracks covered, one doubled up
    assert decisions == [1, 6, 11]  # every 5 ticks, the assignment held in between
    gone = tr.select(np.array([False, True]))  # track 10 destroyed: its drones get new targets at once
    rows = tac.assign(allies, ok, gone)
    assert (rows == 0).all() and (tac.current_ids == 11).all() and decisions[-1] == 13


def test_a_tactics_checkpoint_that_is_missing_or_of_the_drone_layer_is_a_one_line_error(tmp_path):
    with pytest.raises(UserError, match="no such file"):
        load_tactics(tmp_path / "nope.pt")
    torch.save({"actor": {}}, tmp_path / "drone.pt")
    with pytest.raises(UserError, match="not a tactics checkpoint"):
        load_tactics(tmp_path / "drone.pt")
    (tmp_path / "junk.pt").write_bytes(b"not torch")
    with pytest.raises(UserError, match="not a checkpoint"):
        load_tactics(tmp_path / "junk.pt")


def test_the_shipped_tactics_checkpoint_loads_and_a_bad_spec_is_a_one_line_error():
    from policies.tactics import Tactic
    from policies.tactics_net import make_tactic, shipped_tactics_path, tactic_spec

    assert shipped_tactics_path().is_file()
    assert isinstance(make_tactic("learned", PRM), LearnedTactic)
    assert isinstance(make_tactic("threat", PRM), Tactic)
    assert tactic_spec("learned", "x.pt") == "learned:x.pt" and tactic_spec("closest", None) == "closest"
    with pytest.raises(UserError, match="not one of closest, threat, learned"):
        make_tactic("nearest", PRM)
    with pytest.raises(UserError, match="only with --tactic learned"):
        tactic_spec("threat", "x.pt")
