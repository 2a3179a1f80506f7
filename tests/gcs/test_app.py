"""The ground-station application in-process (``gcs.app.station``): records, console, lost links, mirror, tlog."""

from __future__ import annotations

import io
import struct
import time
from importlib import resources

import numpy as np
import pytest

from gcs import console as C
from gcs.app.station import AdsbMirror, Crew, Station, StationConfig
from gcs.store import TrialStore
from policies.script_source import ScriptSource
from policies.supervision import Source
from policies.tracks import TrackArrays
from sim_vehicles.inproc import InprocLink
from sim_vehicles.protocol import codec
from sim_vehicles.protocol.tlog import TlogWriter, split_packets
from sim_vehicles.scenario import load_scenario
from tests.gcs.conftest import free_udp_port


def _station(
    tmp_path, script_text=None, *, link=None, scenario="decoy", lines=None, record=True, policy="heuristic", **cfg
):
    sc = load_scenario(scenario)
    link = link or InprocLink(sc)
    crew = Crew(link, sc, policy=policy)
    sources = []
    if script_text is not None:
        sources.append(ScriptSource(script_text, "test.cuas"))
    out = io.StringIO()
    if lines is not None:
        sources.append(C.LineSource(io.StringIO(lines), out=out))
        time.sleep(0.2)  # the reader thread queues the lines
    config = StationConfig(record=str(tmp_path / "runs") if record else None, status=False, **cfg)
    st = Station(link, crew, config, sources=C.Sources(sources), out=out, status_out=out)
    return st, out


def test_decoy_both_ways_in_process(tmp_path):
    """Tracker, closest tactic, heuristic drone layer: deceived alone, the operator script wins."""
    st, _ = _station(tmp_path)
    alone = st.run_trial(0)
    st.close()
    assert alone.outcome == "defeat"
    shipped = resources.files("policies").joinpath("scripts", "decoy-operator.cuas").read_text()
    st, _ = _station(tmp_path, shipped)
    op = st.run_trial(0)
    st.close()
    assert op.outcome == "success" and op.neutralized == 3 and op.interventions >= 9


def test_store_after_a_trial(tmp_path):
    script = "@3 assign 1 bearing 0 45\n@4 takeover 2\n@6 reward 1 +1\n@8 demo start\n@20 demo stop\n@25 release 2\n@30 quit\n"
    st, _ = _station(tmp_path, script)
    res = st.run_trial(7)
    st.close()
    assert res.outcome == "aborted" and res.ticks == 29 and res.interventions == 7  # quit at tick 30: 29 played
    store = TrialStore.open(tmp_path / "runs")
    (trial,) = store.trials()
    assert trial.outcome == "aborted" and trial.seed == 7 and trial.tactic == "closest" and trial.policy == "heuristic"
    assert trial.tlog_path is None  # the in-process link has no wire to log
    ivs = store.interventions(trial.id)
    assert [i["kind"] for i in ivs] == ["assign", "takeover", "reward", "demo", "demo", "release", "quit"]
    assert ivs[0]["command"] == "assign 1 bearing 0 45" and ivs[0]["drone"] == 1 and ivs[0]["tick"] == 3
    counts = store.sample_counts(trial.id)
    assert counts.get("operator", 0) > 0 and counts.get("ai", 0) > 0
    s = store.samples(trial.id)
    assert set(np.unique(s.source)) <= {"operator", "ai"}
    # drone 2 (index 1) was flown by the operator from tick 4 to 25
    flown = (s.drone == 1) & (s.tick >= 5) & (s.tick < 25)
    assert flown.any() and (s.source[flown] == "operator").all()
    assert np.all(s.reward_h[(s.tick == 6) & (s.drone == 0)] == 1.0)
    assert (s.reward_h[s.tick != 6] == 0).all()
    (demo,) = store.demonstrations(trial.id)
    assert demo["start_tick"] == 8 and demo["stop_tick"] == 20
    assert s.obs.shape[1] == 5 and s.action.shape[1] == 3 and s.next_obs.shape == s.obs.shape
    store.close()


def test_bad_console_input_changes_nothing(tmp_path):
    lines = "fly 1 north\nvel 9 0.5 90\nvel 1 2 90\nassign 1\nstatus\ntracks\nhelp goto\ntakeover 1\n"
    st, out = _station(tmp_path, "@12 quit\n", lines=lines)
    res = st.run_trial(1)
    st.close()
    text = out.getvalue()
    assert res.outcome == "aborted" and res.interventions == 2  # takeover 1, quit
    errors = [ln for ln in text.splitlines() if ln.startswith("? ")]
    assert len(errors) == 4, text
    joined = "\n".join(errors)
    assert "unknown command 'fly'" in joined and "no drone 9" in joined and "SPEED_RATIO" in joined
    assert "tick " in text and "D1" in text  # status answered
    assert "goto D X Y" in text  # help answered
    store = TrialStore.open(tmp_path / "runs")
    assert [i["kind"] for i in store.interventions(res.trial_id)] == ["takeover", "quit"]
    store.close()


class LossyLink(InprocLink):
    """The in-process link where drone ``lost`` (index) stops reporting heartbeats from ``at`` on."""

    def __init__(self, scenario, lost: int, at: int) -> None:
        super().__init__(scenario)
        self.lost, self.at = lost, at

    def _data(self, reward, ally_rewards):
        d = super()._data(reward, ally_rewards)
        if d.status.tick >= self.at:
            d.allies.link_up[self.lost] = False
            d.allies.since_heartbeat_s[self.lost] = 3.5
        return d


def test_lost_ally_is_taken_out_and_its_target_reassigned(tmp_path):
    """Drone 1 is sent after the real threat, then its link is lost: another drone gets that target."""
    sc = load_scenario("decoy")
    link = LossyLink(sc, lost=0, at=60)
    seen = {}
    st, out = _station(tmp_path, "@5 assign 1 bearing 0 45\n@90 quit\n", link=link)
    orig = st.after_act

    def after_act(tick, tracks, actions, decision):
        a = orig(tick, tracks, actions, decision)
        seen[int(tick.status.tick)] = st.decision
        return a

    st.after_act = after_act
    res = st.run_trial(0)
    st.close()
    before = seen[59]
    threat = int(before.target_id[0])
    assert threat >= 0 and before.assign_source[0] == Source.OPERATOR
    after = seen[70]
    assert after.target_id[0] == -1 and not after.has_target[0]  # out of the assignment
    takers = np.flatnonzero(after.target_id == threat)
    assert takers.size and (after.assign_source[takers] == Source.OPERATOR).any()
    assert res.reassigned == 1 and res.lost_links[0]["drone"] == 1 and res.lost_links[0]["to"] >= 2
    assert "D1: link lost" in out.getvalue()


def test_split_packets_and_tlog(tmp_path):
    mav = codec.make_mav(255, 190)
    d = codec.dialect()
    pk = [codec.pack(mav, d.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)) for _ in range(3)]
    assert split_packets(b"".join(pk)) == pk
    w = TlogWriter(tmp_path / "x.tlog")
    w.write(b"".join(pk))
    w.close()
    raw = (tmp_path / "x.tlog").read_bytes()
    assert len(raw) == sum(8 + len(p) for p in pk)
    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(tmp_path / "x.tlog"))
    msgs = []
    while (m := log.recv_match(type="HEARTBEAT")) is not None:
        msgs.append(m)
    assert len(msgs) == 3
    (t_us,) = struct.unpack(">Q", raw[:8])
    assert abs(t_us / 1e6 - time.time()) < 60


@pytest.mark.integration
def test_adsb_mirror_seen_by_a_pymavlink_client():
    from pymavlink import mavutil

    port = free_udp_port()
    client = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=254)
    mirror = AdsbMirror([("127.0.0.1", port)])
    tracks = TrackArrays(
        ids=np.array([4, 9]),
        pos_m=np.array([[3000.0, 4000.0], [1000.0, 3000.0]]),
        vel_m_s=np.array([[0.0, -5.0], [5.0, 0.0]]),
        payload=np.array([3, -1]),
        gcs_controlled=np.zeros(2, dtype=bool),
    )
    got = {}
    deadline = time.monotonic() + 5.0
    while time.monotonic() < deadline and len(got) < 2:
        mirror.update(tracks, force=True)
        m = client.recv_match(type="ADSB_VEHICLE", blocking=True, timeout=0.5)
        if m is not None:
            got[m.callsign] = m
    mirror.close()
    client.close()
    assert set(got) == {"T4", "T9"}
    lat, lon = codec.local_to_geodetic(np.array([[3000.0, 4000.0]]))
    assert abs(got["T4"].lat / 1e7 - lat[0]) < 1e-6 and abs(got["T4"].lon / 1e7 - lon[0]) < 1e-6
    assert abs(got["T4"].heading / 100 - 180.0) < 0.5 and got["T9"].heading // 100 == 90
    assert got["T4"].hor_velocity == 500 and got["T4"].ICAO_address == 0x7C0000 + 4


def test_bad_policy_is_a_user_error(tmp_path):
    from sim_vehicles.errors import UserError

    with pytest.raises(UserError, match="--policy"):
        _station(tmp_path, policy=str(tmp_path / "missing.pt"))
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(UserError, match="bad.pt"):
        _station(tmp_path, policy=str(bad))


def test_pause_holds_a_lockstep_clock_until_resume(tmp_path):
    import os
    import threading

    r, w = os.pipe()
    reader = os.fdopen(r, "r")
    sc = load_scenario("decoy")
    out = io.StringIO()
    sources = C.Sources([ScriptSource("@10 pause\n@15 quit\n", "t.cuas"), C.LineSource(reader, out=out)])
    link = InprocLink(sc)
    st = Station(
        link,
        Crew(link, sc),
        StationConfig(record=str(tmp_path / "runs"), status=False),
        sources=sources,
        out=out,
        status_out=out,
    )
    held = {}

    def operator():  # types once the station has paused (at tick 10, however long that takes), a second later
        deadline = time.monotonic() + 120.0  # bounded: a station that never pauses fails below, it does not hang
        while "paused" not in out.getvalue() and time.monotonic() < deadline:
            time.sleep(0.01)
        held["t0"] = time.monotonic()
        time.sleep(1.0)
        os.write(w, b"status\nresume\n")

    threading.Thread(target=operator, daemon=True).start()
    res = st.run_trial(0)
    st.close()
    os.close(w)
    assert time.monotonic() - held["t0"] >= 1.0  # the clock stood still until resume
    assert res.outcome == "aborted" and res.ticks == 14
    assert "paused" in out.getvalue() and "resumed" in out.getvalue() and "PAUSED" in out.getvalue()
    store = TrialStore.open(tmp_path / "runs")
    assert [i["kind"] for i in store.interventions(res.trial_id)] == ["pause", "resume", "quit"]
    store.close()


def test_a_script_plays_again_in_every_trial(tmp_path):
    st, _ = _station(tmp_path, "@3 takeover 1\n@5 quit\n")
    first, second = st.run_trial(0), st.run_trial(1)
    st.close()
    for res in (first, second):
        assert res.outcome == "aborted" and res.ticks == 4 and res.interventions == 2
    assert second.trial_id == first.trial_id + 1


class _Node:
    def __init__(self, log, path):
        self.log, self.path = log, path

    def set_object(self, *a, **k):
        self.log.append(("object", self.path))

    def set_transform(self, *a, **k):
        self.log.append(("transform", self.path))

    def set_property(self, name, value):
        self.log.append(("property", self.path, name, value))


class _Vis:
    """A stand-in for ``meshcat.Visualizer``: records what the viewer draws."""

    def __init__(self):
        self.log = []

    def __getitem__(self, path):
        return _Node(self.log, path)


def test_viewer_gets_the_gcs_picture_throttled(tmp_path):
    pytest.importorskip("meshcat")
    from gcs.viewer import Viewer

    sc = load_scenario("decoy")
    vis = _Vis()
    viewer = Viewer(sc.params, visualizer=vis, max_fps=1e6)
    scenes = []
    orig = viewer.update
    viewer.update = lambda scene: (scenes.append(scene), orig(scene))[1]
    link = InprocLink(sc)
    st = Station(link, Crew(link, sc), StationConfig(record=None, status=False, max_ticks=40), viewer=viewer)
    res = st.run_trial(0)
    st.close()
    assert res.outcome == "stopped" and viewer.frames >= 40
    last = scenes[-1]
    assert last.ally_pos_m.shape == (5, 2) and last.track_ids is not None and len(last.track_ids) >= 1
    assert last.track_cov.shape == (len(last.track_ids), 2, 2) and last.assignments.shape == (5,)
    assert last.enemy_pos_m is None  # never truth
    assert any(e[0] == "object" for e in vis.log)
    slow = Viewer(sc.params, visualizer=_Vis(), max_fps=2.0)
    st = Station(link, Crew(link, sc), StationConfig(record=None, status=False, max_ticks=40), viewer=slow)
    t0 = time.monotonic()
    st.run_trial(0)
    wall = time.monotonic() - t0
    st.close()
    assert 1 <= slow.frames <= 2.0 * wall + 2  # at most the screen rate (+ the first frame and the final flush)


def test_a_command_for_a_drone_whose_link_is_lost_is_one_line_and_changes_nothing(tmp_path):
    """Drone 2 loses its link at tick 20: its takeover at 30 is refused in one line (no order,
    no intervention); ``all`` at 31 applies to the drones that are up; its release still works."""
    sc = load_scenario("decoy")
    link = LossyLink(sc, lost=1, at=20)
    st, out = _station(tmp_path, "@30 takeover 2\n@31 takeover all\n@32 release 2\n@40 quit\n", link=link)
    flown = {}
    orig = st.after_act

    def after_act(tick, tracks, actions, decision):
        a = orig(tick, tracks, actions, decision)
        flown[int(tick.status.tick)] = st.orders.flown.copy()
        return a

    st.after_act = after_act
    res = st.run_trial(0)
    st.close()
    refused = [ln for ln in out.getvalue().splitlines() if ln.startswith("? D2 ")]
    assert refused == ["? D2 has lost its link: takeover 2 not applied"], out.getvalue()
    assert not flown[30][1] and not flown[31][1] and flown[31][[0, 2, 3, 4]].all()
    assert res.interventions == 3  # takeover all, release 2, quit
