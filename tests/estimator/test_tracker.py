"""The tracker on small hand-built cases: life cycle, fusion, friend or foe, classification, bad input."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from estimator.config import TrackerConfig
from estimator.tracker import Tracker
from sim_vehicles.scans import Scan

GR = np.array([0.0, 0.0])


def scan(t, pos, kind="ground_radar", sensor=GR, payload=None, sid=None):
    pos = np.asarray(pos, dtype=float).reshape(-1, 2)
    pl = np.full(pos.shape[0], -1) if payload is None else np.asarray(payload)
    return Scan(
        t_s=t,
        sensor_id=sid or f"{kind}-x",
        sensor_kind=kind,
        sensor_pos_m=np.asarray(sensor, dtype=float),
        pos_m=pos,
        payload=pl,
    )


def straight(t, start=(1000.0, 500.0), vel=(-4.0, 3.0)):
    return np.asarray(start) + t * np.asarray(vel)


def test_one_target_is_confirmed_on_the_second_hit_and_keeps_its_id():
    tr = Tracker(TrackerConfig(), None)
    rng = np.random.default_rng(0)
    ids = set()
    for k in range(30):
        t = float(k)
        tracks = tr.step(t, [scan(t, straight(t) + rng.uniform(-2, 2, 2))], np.zeros((0, 2)))
        assert len(tracks) == 1
        assert tracks.confirmed[0] == (k >= 1)
        ids.add(int(tracks.ids[0]))
    assert ids == {1}
    np.testing.assert_allclose(tracks.pos_m[0], straight(29.0), atol=3.0)
    np.testing.assert_allclose(tracks.vel_m_s[0], [-4.0, 3.0], atol=0.5)
    assert tracks.cov.shape == (1, 4, 4) and tracks.pos_cov_m2.shape == (1, 2, 2)


@pytest.mark.parametrize("merge_chi2", [4.0, 0.0])
def test_a_duplicate_track_is_merged_into_the_better_one_and_counted(merge_chi2):
    """A second track with the state of a confirmed one (fewer hits, younger) is dropped at the
    next tick, counted as a merge and a deletion; the first keeps its id. ``merge_chi2 = 0``
    turns the search off: both live on."""
    import dataclasses

    tr = Tracker(dataclasses.replace(TrackerConfig(), merge_chi2=merge_chi2), None)
    for k in range(5):
        tracks = tr.step(float(k), [scan(float(k), straight(float(k)))], np.zeros((0, 2)))
    assert len(tracks) == 1 and tr.stats.merges == 0
    deleted = tr.stats.deletions
    tr._append({key: v[:1].copy() for key, v in tr._st.items()}, 1, 4.0)  # the duplicate, hits 0
    far = np.array([-3000.0, -2000.0])  # and a track far away, that must not be touched
    tr._append({key: v[:1].copy() for key, v in tr._st.items()}, 1, 4.0)
    tr._st["x"][-1, :2] = far
    tracks = tr.step(5.0, [scan(5.0, straight(5.0)), scan(5.0, far, sid="gr-2")], np.zeros((0, 2)))
    if merge_chi2 > 0:
        assert list(tracks.ids) == [1, 3]
        assert tr.stats.merges == 1 and tr.stats.deletions == deleted + 1
    else:
        assert list(tracks.ids) == [1, 2, 3]
        assert tr.stats.merges == 0 and tr.stats.deletions == deleted


def test_several_sensors_in_one_tick_make_one_track():
    tr = Tracker(TrackerConfig(), None)
    for k in range(5):
        t = float(k)
        p = straight(t)
        scans = [
            scan(t, p + [1.0, 0.0], "rf", sensor=(0, 0), sid="rf-1"),
            scan(t, p - [0.0, 1.5], "rf", sensor=(2000, 0), sid="rf-2"),
            scan(t, p + [0.5, 0.5], "drone_radar", sensor=p + [100, 0], sid="dr-1"),
        ]
        tracks = tr.step(t, scans, np.zeros((0, 2)))
        assert len(tracks) == 1
    assert tracks.gcs_controlled[0]


def test_fusion_modes_agree_when_nothing_is_ambiguous():
    rng = np.random.default_rng(1)
    batches = []
    for k in range(15):
        t = float(k)
        a, b = straight(t), straight(t, start=(-800.0, 900.0), vel=(5.0, -1.0))
        batches.append(
            (
                t,
                [
                    scan(t, [a + rng.uniform(-2, 2, 2), b + rng.uniform(-2, 2, 2)], sid="gr-1"),
                    scan(t, [b + rng.uniform(-2, 2, 2)], "drone_radar", sensor=b + [50, 0], sid="dr-1"),
                    scan(t, [a + rng.uniform(-2, 2, 2)], "rf", sensor=(300, 300), sid="rf-1"),
                ],
            )
        )
    out = {}
    for mode in ("batch", "sequential"):
        # the weak-update rescue looks at a scan's detections as a whole, so it is off here
        tr = Tracker(TrackerConfig(fusion=mode, weak_update_ratio=0.0), None)
        for t, scans in batches:
            tracks = tr.step(t, scans, np.zeros((0, 2)))
        out[mode] = tracks
    assert len(out["batch"]) == len(out["sequential"]) == 2
    order = [np.argsort(out[m].pos_m[:, 0]) for m in ("batch", "sequential")]
    np.testing.assert_allclose(out["batch"].pos_m[order[0]], out["sequential"].pos_m[order[1]], atol=1e-6)
    np.testing.assert_allclose(out["batch"].cov[order[0]], out["sequential"].cov[order[1]], atol=1e-6)


def test_detections_of_allies_are_dropped():
    tr = Tracker(TrackerConfig(), None)
    ally = np.array([[500.0, 500.0], [520.0, 480.0]])
    for k in range(10):
        t = float(k)
        ally = ally + [1.0, 0.0]
        enemy = straight(t)
        dets = np.vstack((ally + [0.8, -1.0], enemy))
        tracks = tr.step(t, [scan(t, dets, "drone_radar", sensor=(400.0, 400.0))], ally)
    assert len(tracks) == 1
    np.testing.assert_allclose(tracks.pos_m[0], straight(9.0), atol=3.0)
    assert tr.stats.friendly_detections == 20


def test_an_enemy_next_to_an_ally_is_still_tracked():
    tr = Tracker(TrackerConfig(), None)
    for k in range(10):
        t = float(k)
        enemy = straight(t)
        ally = enemy + [12.0, 0.0]  # escorting at 12 m
        sensor = enemy + [150.0, 150.0]
        tracks = tr.step(
            t, [scan(t, np.vstack((enemy + [0.5, 0.2], ally + [-0.3, 0.4])), "drone_radar", sensor=sensor)], ally[None]
        )
    assert len(tracks) == 1 and tracks.confirmed[0]
    np.testing.assert_allclose(tracks.pos_m[0], straight(9.0), atol=2.0)


def test_payload_from_eo_reports_and_the_bayesian_rule():
    tr = Tracker(TrackerConfig(payload_correct_prob=0.9, payload_confident_prob=0.8), None)
    p = straight(0.0)
    tracks = tr.step(0.0, [scan(0.0, p, "ground_radar")], None)
    assert tracks.payload[0] == -1
    tracks = tr.step(1.0, [scan(1.0, straight(1.0), "eo", sensor=straight(1.0) + [80, 0], payload=[3])], None)
    assert tracks.payload[0] == 3
    assert tracks.payload_prob[0, 3] == pytest.approx(0.9)
    # one contradicting report does not flip a class confirmed twice
    tr.step(2.0, [scan(2.0, straight(2.0), "eo", sensor=straight(2.0) + [80, 0], payload=[3])], None)
    tracks = tr.step(3.0, [scan(3.0, straight(3.0), "eo", sensor=straight(3.0) + [80, 0], payload=[0])], None)
    assert tracks.payload[0] == 3


def test_a_coasting_track_is_deleted_after_max_coast():
    tr = Tracker(TrackerConfig(max_coast_s=5.0), None)
    for k in range(3):
        tr.step(float(k), [scan(float(k), straight(float(k)))], None)
    for k in range(3, 9):
        tracks = tr.step(float(k), [], None)
        assert len(tracks) == (1 if k - 2 <= 5 else 0)
        if len(tracks):  # the snapshot's counters while it coasts
            assert (tracks.age_ticks[0], tracks.hits[0], tracks.t_last_update_s[0]) == (k + 1, 3, 2.0)
            assert not tracks.gcs_controlled[0]


def test_a_tentative_track_without_a_second_hit_is_deleted():
    tr = Tracker(TrackerConfig(confirm_m=2, confirm_n=3), None)
    tr.step(0.0, [scan(0.0, [[100.0, 100.0]])], None)
    assert len(tr.step(1.0, [], None)) == 1
    assert len(tr.step(2.0, [], None)) == 0


def test_a_gcs_track_no_rf_sensor_hears_any_more_is_deleted():
    tr = Tracker(TrackerConfig(rf_max_misses=3), None)
    for k in range(4):
        t = float(k)
        tracks = tr.step(t, [scan(t, straight(t), "rf", sensor=(0, 0))], None)
    assert tracks.gcs_controlled[0]
    for k in range(4, 7):
        t = float(k)
        tracks = tr.step(t, [scan(t, np.zeros((0, 2)), "rf", sensor=(0, 0))], None)
    assert len(tracks) == 0


def test_ids_are_never_reused():
    tr = Tracker(TrackerConfig(), None)
    tr.step(0.0, [scan(0.0, [[100.0, 100.0]])], None)
    tr.step(1.0, [], None)
    tr.step(2.0, [], None)
    tracks = tr.step(3.0, [scan(3.0, [[-900.0, 100.0]])], None)
    assert tracks.ids.tolist() == [2]


def test_bad_input_never_raises_and_is_counted():
    tr = Tracker(TrackerConfig(), None)
    tr.step(0.0, [scan(0.0, [[100.0, 100.0], [np.nan, 5.0]])], None)
    assert tr.stats.bad_detections == 1
    bad_kind = Scan(
        t_s=1.0,
        sensor_id="x",
        sensor_kind="sonar",
        sensor_pos_m=np.zeros(2),
        pos_m=np.ones((1, 2)),
        payload=np.array([-1]),
    )
    bad_pos = Scan(
        t_s=1.0,
        sensor_id="y",
        sensor_kind="eo",
        sensor_pos_m=np.array([np.inf, 0.0]),
        pos_m=np.ones((1, 2)),
        payload=np.array([-1]),
    )
    ragged = Scan(
        t_s=1.0,
        sensor_id="z",
        sensor_kind="eo",
        sensor_pos_m=np.zeros(2),
        pos_m=np.ones((2, 2)),
        payload=np.array([-1]),
    )
    tracks = tr.step(1.0, [bad_kind, bad_pos, ragged, scan(1.0, [[101.0, 100.0]])], np.array([[np.nan, 1.0]]))
    assert tr.stats.bad_scans == 3
    assert len(tracks) == 1 and tracks.confirmed[0]
    before = tr.step(0.5, [scan(0.5, [[0.0, 0.0]])], None)  # time going backwards
    assert tr.stats.bad_ticks == 1 and len(before) == 1
    tr.step(float("nan"), [], None)
    assert tr.stats.bad_ticks == 2
    tr.step(2.0, None, None)


@pytest.mark.parametrize("model", ["cv", "imm", "cv-filterpy"])
def test_every_motion_model_tracks_a_turning_target(model):
    tr = Tracker(TrackerConfig(motion_model=model), None)
    pos, vel = np.array([500.0, 0.0]), np.array([0.0, 5.0])
    rng = np.random.default_rng(2)
    ids = set()
    for k in range(40):
        if k == 20:
            vel = np.array([-5.0, 0.0])
        pos = pos + vel
        sensor = pos + [200.0, 0.0]
        tracks = tr.step(float(k), [scan(float(k), pos + rng.uniform(-2, 2, 2), "drone_radar", sensor=sensor)], None)
        ids.update(tracks.ids[tracks.confirmed].tolist())
    assert len(ids) == 1
    np.testing.assert_allclose(tracks.pos_m[0], pos, atol=4.0)


def test_records_have_the_section_5_fields():
    tr = Tracker(TrackerConfig(), None)
    tr.step(0.0, [scan(0.0, [[100.0, 100.0]])], None)
    rec = tr.step(1.0, [scan(1.0, [[101.0, 100.0]])], None).records()
    assert set(rec[0]) == {"id", "pos", "vel", "payload", "confirmed"}
    assert rec[0]["confirmed"] is True and rec[0]["payload"] == -1


_val = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.floats(-1e4, 1e4), st.just(1e300))


@settings(max_examples=150, deadline=None)
@given(
    data=st.lists(
        st.tuples(
            st.sampled_from(["ground_radar", "drone_radar", "eo", "rf", "sonar", "", None]),
            st.lists(_val, min_size=0, max_size=3),
            st.lists(st.lists(_val, min_size=2, max_size=2), min_size=0, max_size=6),
            st.lists(st.integers(-5, 9), min_size=0, max_size=6),
        ),
        max_size=6,
    ),
    t=st.one_of(st.floats(-1.0, 100.0), st.just(float("nan"))),
    allies=st.lists(st.lists(_val, min_size=2, max_size=2), max_size=4),
)
def test_step_never_raises_on_garbage(data, t, allies):
    tr = Tracker(TrackerConfig(), None)
    tr.step(0.0, [scan(0.0, [[100.0, 100.0]])], None)
    scans = []
    for kind, spos, pos, payload in data:
        scans.append(
            Scan(
                t_s=t,
                sensor_id="g",
                sensor_kind=kind,
                sensor_pos_m=np.array(spos, dtype=float),
                pos_m=np.array(pos, dtype=float).reshape(-1, 2) if pos else np.zeros((0, 2)),
                payload=np.array(payload, dtype=np.int64),
            )
        )
    out = tr.step(t, scans, np.array(allies, dtype=float).reshape(-1, 2) if allies else None)
    assert np.isfinite(out.pos_m).all() and np.isfinite(out.cov).all()
    tr.step(t + 1.0 if np.isfinite(t) else 1.0, scans, None)


def test_onboard_tracks_go_unconfirmed_at_once_ground_radar_tracks_coast():
    tr = Tracker(TrackerConfig(confirmed_coast_onboard_s=1.0), None)
    for k in range(5):
        t = float(k)
        p = straight(t)
        tr.step(
            t,
            [
                scan(t, p, "drone_radar", sensor=p + [100, 0], sid="dr-1"),
                scan(t, straight(t, start=(-500, 0)), "ground_radar", sid="gr-1"),
            ],
            None,
        )
    ids = tr.tracks.ids.copy()
    tracks = tr.step(5.0, [], None)
    assert tracks.confirmed.all()  # one tick without detection: still confirmed
    tracks = tr.step(6.0, [], None)
    by_id = dict(zip(tracks.ids.tolist(), tracks.confirmed.tolist()))
    assert by_id[int(ids[0])] is False  # the drone-radar track (a neutralized drone vanishes)
    assert by_id[int(ids[1])] is True  # the ground-radar track coasts (the beam comes back)
    p = straight(7.0)
    tracks = tr.step(7.0, [scan(7.0, p, "drone_radar", sensor=p + [100, 0])], None)
    assert dict(zip(tracks.ids.tolist(), tracks.confirmed.tolist()))[int(ids[0])] is True  # same id back


def test_last_detection_track_names_what_each_detection_did():
    tr = Tracker(TrackerConfig(), None)
    ally = np.array([[300.0, 300.0]])
    tr.step(0.0, [scan(0.0, [[100.0, 100.0], [300.5, 299.5]], "drone_radar", sensor=(250.0, 250.0))], ally)
    got = tr.last_detection_track
    assert got.shape == (2,) and got[0] == tr.tracks.ids[0] and got[1] == -2


def test_a_track_inside_the_ground_radar_beam_without_detection_is_deleted():
    """The beam's extent is inferred from the radar's own detections of the tick."""
    tr = Tracker(TrackerConfig(gr_max_misses=3, max_coast_s=100.0), None)
    others = [np.array([1000.0 * np.cos(a), 1000.0 * np.sin(a)]) for a in (-0.5, -0.2, 0.3, 0.5)]
    target = np.array([1200.0, 0.0])  # bearing 0: inside the hull of the others' bearings
    for k in range(4):
        tr.step(float(k), [scan(float(k), np.vstack(others + [target]), sid="gr-1")], None)
    tid = int(tr.tracks.ids[-1])
    for k in range(4, 7):  # the target is gone (neutralized); the beam still covers its place
        tracks = tr.step(float(k), [scan(float(k), np.vstack(others), sid="gr-1")], None)
    assert tid not in tracks.ids.tolist()
    assert len(tracks) == 4


@pytest.mark.parametrize("ratio, tracks_expected", [(3.0, 1), (0.0, 2)])
def test_a_reversing_target_keeps_its_track_when_only_coarse_detections_gate(ratio, tracks_expected):
    """A decoy reverses: its precise drone-radar detection falls outside the track's gate while a
    coarse ground-radar one still gates. The track must follow the precise one, not start a new
    track and coast on the coarse ones."""
    tr = Tracker(TrackerConfig(weak_update_ratio=ratio), None)
    rng = np.random.default_rng(5)
    pos, vel = np.array([2500.0, 0.0]), np.array([0.0, 9.0])
    gr = np.array([0.0, 0.0])  # the jump is across its line of sight, where it is coarse
    ids = set()
    for k in range(30):
        if k == 15:
            vel = np.array([0.0, -9.0])  # flees straight back
        pos = pos + vel
        sensor = pos + [150.0, 0.0]
        scans = [
            scan(float(k), pos + rng.uniform(-0.5, 0.5, 2), "drone_radar", sensor=sensor, sid="dr-1"),
            scan(float(k), pos + [rng.uniform(-4, 4), rng.uniform(-15, 15)], "ground_radar", sensor=gr, sid="gr-1"),
        ]
        tracks = tr.step(float(k), scans, None)
        ids.update(tracks.ids[tracks.confirmed].tolist())
    assert len(ids) == tracks_expected, ids  # without the rule, a second track starts
    if tracks_expected == 1:
        np.testing.assert_allclose(tracks.pos_m[tracks.confirmed][0], pos, atol=3.0)


def test_flat_scans_of_a_scan_list_track_exactly_like_the_list():
    """A ``ScanList`` carries its detections as flat arrays (the tracker then skips concatenating
    the scans); the tracks must be the same as from the plain list of the same scans."""
    from estimator.scenario_run import record
    from sim_vehicles.params import WorldParams
    from sim_vehicles.scans import ScanList

    data = record("decoy", seed=1, ticks=60, chase_fraction=0.5)
    assert isinstance(data[0].scans, ScanList) and data[0].scans.flat is not None
    a, b = Tracker(TrackerConfig(), WorldParams()), Tracker(TrackerConfig(), WorldParams())
    for td in data:
        ta = a.step(td.t_s, td.scans, td.ally_pos_m)
        tb = b.step(td.t_s, list(td.scans), td.ally_pos_m)
        assert ta.ids.tolist() == tb.ids.tolist()
        np.testing.assert_array_equal(ta.pos_m, tb.pos_m)
        np.testing.assert_array_equal(ta.cov, tb.cov)
        np.testing.assert_array_equal(a.last_detection_track, b.last_detection_track)
    assert a.stats.births > 0


def test_changing_a_scan_list_drops_its_flat_arrays():
    from sim_vehicles.scans import ScanList

    s = ScanList.from_spans(
        0.0,
        ["dr-1", "eo-1"],
        ["drone_radar", "eo"],
        np.zeros((2, 2)),
        [0, 2],
        [2, 3],
        np.arange(8.0).reshape(4, 2),
        np.array([-1, -1, 2, 0]),
    )
    assert [len(x) for x in s] == [2, 1] and s.flat[3].tolist() == [[0, 1], [2, 3], [4, 5]]
    for change in (
        lambda s: s.append(s[0]),
        lambda s: s.pop(),
        lambda s: s.__setitem__(0, s[1]),
        lambda s: s.__delitem__(0),
        lambda s: s.extend([]),
        lambda s: s.sort(key=len),
    ):
        t = ScanList(list(s), s.flat)
        change(t)
        assert t.flat is None
    tr = Tracker()
    t = ScanList(list(s), s.flat)
    t.pop()  # the flat arrays would still hold the EO detection: the tracker must not use them
    tr.step(0.0, t, None)
    assert tr.last_detection_track.size == 2


def test_malformed_flat_arrays_fall_back_to_the_scans():
    from sim_vehicles.scans import ScanList

    good = [scan(0.0, [[100.0, 100.0], [np.nan, 5.0]]), scan(0.0, [[300.0, 100.0]])]
    want = Tracker()
    want.step(0.0, good, None)
    flat = ScanList(good).flat  # None: built from a list, no arrays
    assert flat is None
    codes, spos = np.array([1, 1]), np.zeros((2, 2))
    for bad in (
        (codes, spos, np.array([2, 2]), np.ones((3, 2)), np.zeros(3, int)),  # lengths do not add up
        (np.array([1, 9]), spos, np.array([2, 1]), np.ones((3, 2)), np.zeros(3, int)),  # unknown kind
        (codes, np.full((2, 2), np.nan), np.array([2, 1]), np.ones((3, 2)), np.zeros(3, int)),
        (codes, spos, np.array([2, 1]), np.ones((3, 2)), np.zeros(3)),  # float payloads
        ("not", "arrays"),
    ):
        tr = Tracker()
        tracks = tr.step(0.0, ScanList(good, bad), None)
        assert tr.stats.bad_detections == 1 and len(tracks) == len(want.tracks)
        np.testing.assert_array_equal(tracks.pos_m, want.tracks.pos_m)


@pytest.mark.parametrize("scenario,seed,ticks", [("decoy", 1, 60), ("default", 2, 60), ("overloaded", 3, 15)])
def test_the_compiled_first_pass_tracks_as_the_readable_one(scenario, seed, ticks, monkeypatch):
    """``passes.first_pass``'s kernel (the first pass in one call) leaves every track, counter and
    detection label that its readable form (``gate``, ``assign``, ... step by step) leaves."""
    from estimator import tracker as tracker_module
    from estimator.passes import first_pass
    from policies.rollout import make_tracker
    from sim_vehicles.inproc import InprocLink
    from sim_vehicles.world import AllyActions

    link = InprocLink(scenario)
    tick = link.reset(seed)
    g = np.random.default_rng(seed)
    stream = [tick]
    for _ in range(ticks):
        act = AllyActions.hold(len(tick.allies), max(len(link.world.params.p_gr_m), 1))
        act.speed_ratio[:], act.move_angle_rad[:] = g.random(len(tick.allies)), g.uniform(-4, 4, len(tick.allies))
        tick = link.step(act)
        stream.append(tick)
    results = []
    for form in (first_pass.compiled(), first_pass.reference):
        monkeypatch.setattr(tracker_module, "first_pass", form)
        tr = make_tracker(link.scenario)
        out = []
        for t in stream:
            s = tr.step(t.t_s, t.scans, t.allies.pos_m[t.allies.functional])
            out.append(
                (
                    s.ids.tobytes(),
                    s.pos_m.tobytes(),
                    s.cov.tobytes(),
                    s.confirmed.tobytes(),
                    tr.last_detection_track.tobytes(),
                )
            )
        results.append((out, vars(tr.stats).copy()))
    assert results[0] == results[1]


@pytest.mark.parametrize("gap_m", [12.0, 3.0, 0.5])
def test_the_compiled_first_pass_near_an_ally_as_the_readable_one(gap_m, monkeypatch):
    """An enemy escorted at ``gap_m``: its detections fall inside the ally's gate while the ally
    takes its own (what ``near_ally`` keeps from births); the one-call first pass must leave
    what its readable form leaves."""
    from estimator import tracker as tracker_module
    from estimator.passes import first_pass

    rng = np.random.default_rng(int(gap_m * 10))
    stream = []
    for k in range(12):
        t = float(k)
        enemy = straight(t)
        ally = enemy + [gap_m, 0.0]
        sensor = enemy + [150.0, 150.0]
        dets = np.vstack((enemy + rng.normal(size=2) * 0.5, ally + rng.normal(size=2) * 0.5))
        stream.append(
            (t, [scan(t, dets, "drone_radar", sensor=sensor), scan(t, dets[:1] + 1.0, "ground_radar")], ally[None])
        )
    results = []
    for form in (first_pass.compiled(), first_pass.reference):
        monkeypatch.setattr(tracker_module, "first_pass", form)
        tr = Tracker(TrackerConfig(), None)
        out = []
        for t, scans, allies in stream:
            s = tr.step(t, scans, allies)
            out.append((s.ids.tobytes(), s.pos_m.tobytes(), s.cov.tobytes(), tr.last_detection_track.tobytes()))
        results.append((out, vars(tr.stats).copy()))
    assert results[0] == results[1]
