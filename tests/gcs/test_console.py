"""The operator console: parsing, track designations, scripts, the line reader, the printouts."""

from __future__ import annotations

import dataclasses
import io
import math
import os
import pty
import select
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs import console as C
from policies import orders as O
from policies.designations import BearingTrack, NearestTrack, TrackId, resolve_track
from policies.script_source import ScriptSource, shipped_scripts
from policies.standing_orders import StandingOrders
from sim_vehicles.errors import UserError
from sim_vehicles.scenario import load_scenario
from sim_vehicles.world import AllyActions, World

# -- parsing ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "line, expected",
    [
        ("status", O.Status()),
        ("  tracks   # what do we see", O.Tracks()),
        ("takeover 2", O.Takeover(drone=2)),
        ("release 5", O.Release(drone=5)),
        ("vel 1 0.5 -90", O.Vel(drone=1, speed_ratio=0.5, angle_deg=-90.0)),
        ("goto 3 2500 3100.5", O.Goto(drone=3, x_m=2500.0, y_m=3100.5)),
        ("assign 1 7", O.Assign(drone=1, target=TrackId(id=7))),
        ("assign 1 nearest 4400 3000", O.Assign(drone=1, target=NearestTrack(x_m=4400.0, y_m=3000.0))),
        ("assign 2 bearing 0", O.Assign(drone=2, target=BearingTrack(bearing_deg=0.0))),
        ("assign 2 bearing 180 20", O.Assign(drone=2, target=BearingTrack(bearing_deg=180.0, tol_deg=20.0))),
        ("unassign 4", O.Unassign(drone=4)),
        ("FIRE 1 Jam", O.Fire(drone=1, effector="jam")),
        ("reward 2 +1", O.Reward(drone=2, value=1)),
        ("reward 2 -1", O.Reward(drone=2, value=-1)),
        ("pause", O.Pause()),
        ("resume", O.Resume()),
        ("demo start", O.Demo(action="start")),
        ("demo stop", O.Demo(action="stop")),
        ("help", O.Help()),
        ("help vel", O.Help(topic="vel")),
        ("quit", O.Quit()),
        ("exit", O.Quit()),
    ],
)
def test_parse(line, expected):
    cmd = O.parse_command(line, n_drones=5)
    assert cmd == expected and type(cmd) is type(expected)
    assert cmd.text == line.split("#")[0].strip()
    assert cmd.kind == type(expected).kind
    with pytest.raises(dataclasses.FrozenInstanceError):
        cmd.drone = 3  # type: ignore[misc]


def test_blank_and_comment_lines():
    assert O.parse_command("") is None and O.parse_command("   # just a note") is None


def test_index_and_angle():
    cmd = O.parse_command("vel 3 1 270")
    assert cmd.index == 2 and cmd.angle_rad == pytest.approx(-math.pi / 2)
    assert O.parse_command("status").index is None


@pytest.mark.parametrize(
    "line, words",
    [
        ("launch 1", "unknown command"),
        ("takeover", "expected 1 argument"),
        ("takeover 6", "no drone 6"),
        ("takeover 0", "no drone 0"),
        ("takeover one", "sysid"),
        ("vel 1 1.5 0", "SPEED_RATIO must be in [0, 1]"),
        ("vel 1 -0.1 0", "SPEED_RATIO must be in [0, 1]"),
        ("vel 1 0.5 400", "ANGLE_DEG"),
        ("vel 1 0.5 nan", "finite"),
        ("vel 1 fast 0", "must be a number"),
        ("goto 1 3000", "expected 3 arguments"),
        ("fire 1 laser", "no effector"),
        ("reward 1 +2", "+1, -1 or approach"),
        ("intercept 1 0", "RANGE_M must be positive"),
        ("intercept 1 5 6", "expected 1 or 2 arguments"),
        ("fire all emp", "D must be a drone"),
        ("assign 1", "expected D TRACK"),
        ("assign 1 nearest 3", "'nearest' takes X Y"),
        ("assign 1 bearing 0 0", "TOL"),
        ("assign 1 left", "TRACK must be"),
        ("assign 1 -3", "not negative"),
        ("demo go", "start or stop"),
        ("help nothing", "no command"),
        ("pause now", "expected 0 arguments"),
        ('goto 1 "3000', "cannot read"),
    ],
)
def test_bad_lines_give_one_line_of_help(line, words):
    with pytest.raises(O.CommandError) as info:
        O.parse_command(line, n_drones=5)
    msg = str(info.value)
    assert words in msg and "\n" not in msg
    assert "usage:" in msg or "commands:" in msg


@settings(max_examples=300, deadline=None)
@given(st.text(max_size=40))
def test_parser_never_raises_anything_else(line):
    try:
        O.parse_command(line, n_drones=3)
    except O.CommandError as exc:
        assert "\n" not in str(exc)


@pytest.mark.parametrize(
    "line, expected",
    [
        ("assign 2 T2", O.Assign(drone=2, target=TrackId(id=2))),
        ("assign 2 t2", O.Assign(drone=2, target=TrackId(id=2))),
        ("assign 2 2", O.Assign(drone=2, target=TrackId(id=2))),
        ("assign 1 T0", O.Assign(drone=1, target=TrackId(id=0))),
        ("assign D3 T17", O.Assign(drone=3, target=TrackId(id=17))),
        ("takeover D2", O.Takeover(drone=2)),
        ("vel d1 0.5 90", O.Vel(drone=1, speed_ratio=0.5, angle_deg=90.0)),
    ],
)
def test_ids_are_accepted_as_status_and_tracks_print_them(line, expected):
    cmd = O.parse_command(line, n_drones=5)
    assert cmd == expected and type(cmd) is type(expected)


def test_every_track_id_tracks_prints_can_be_assigned():
    printed = C.format_tracks(IDS, POS)
    tokens = [row.split()[0] for row in printed.splitlines()[1:]]
    assert sorted(tokens) == ["T12", "T15", "T4", "T9"]
    for tok in tokens:
        assert O.parse_command(f"assign 1 {tok}", n_drones=3).target == TrackId(id=int(tok[1:]))
    drones = [row.split()[0] for row in C.format_status(1, 1.0, np.zeros((3, 2)), np.ones(3, bool)).splitlines()[1:]]
    assert [O.parse_command(f"takeover {d}", n_drones=3).drone for d in drones] == [1, 2, 3]


@pytest.mark.parametrize(
    "line, words",
    [
        ("assign 1 T", "TRACK must be"),
        ("assign 1 Tx", "TRACK must be"),
        ("assign 1 X2", "TRACK must be"),
        ("assign 1 T-3", "not negative"),
        ("assign T1 T2", "D must be a drone's sysid"),
        ("takeover D", "D must be a drone's sysid"),
        ("takeover D9", "no drone 9"),
    ],
)
def test_prefixed_ids_that_are_still_wrong(line, words):
    with pytest.raises(O.CommandError, match=words) as info:
        O.parse_command(line, n_drones=5)
    assert "\n" not in str(info.value)


def test_counts_take_the_right_number():
    assert [O.plural(n, "track") for n in (0, 1, 2)] == ["0 tracks", "1 track", "2 tracks"]
    assert [O.plural(n, "enemy", "enemies") for n in (0, 1, 2)] == ["0 enemies", "1 enemy", "2 enemies"]
    one = C.format_tracks(np.array([5]), np.array([[3100.0, 3000.0]]))
    assert one.splitlines()[0].startswith("1 track (")
    assert C.format_tracks(IDS, POS).splitlines()[0].startswith("4 tracks (")
    assert "  1 drone, 1 up" in C.format_status(3, 3.0, np.zeros((1, 2)), np.ones(1, bool)).splitlines()[0]
    assert "  2 drones, 2 up" in C.format_status(3, 3.0, np.zeros((2, 2)), np.ones(2, bool)).splitlines()[0]
    with pytest.raises(O.CommandError, match="expected 1 argument, got 0"):
        O.parse_command("takeover")
    with pytest.raises(O.CommandError, match="expected 3 arguments, got 1"):
        O.parse_command("vel 1")
    with pytest.raises(O.CommandError, match=r"no drone 2 \(the only drone is 1\)"):
        O.parse_command("takeover 2", n_drones=1)
    with pytest.raises(UserError, match=r"x.cuas:1: no drone 2 \(this trial has drone 1 only\)"):
        ScriptSource("takeover 2", "x.cuas").check_drones(1)


def test_help_text_covers_every_command():
    assert len(O.help_text().splitlines()) == len(O.USAGE)
    assert O.help_text("assign").startswith("assign D TRACK")


# -- track designations ----------------------------------------------------------------------


IDS = np.array([4, 9, 12, 15])
POS = np.array([[4300.0, 3100.0], [2650.0, 3100.0], [2600.0, 2900.0], [3000.0, 1000.0]])


def test_resolve_by_id():
    assert resolve_track(TrackId(id=9), IDS, POS) == 9
    assert resolve_track(TrackId(id=10), IDS, POS) is None


def test_resolve_nearest_only_confirmed():
    ref = NearestTrack(x_m=2600.0, y_m=3000.0)
    assert resolve_track(ref, IDS, POS) in (9, 12)
    assert resolve_track(ref, IDS, POS, confirmed=np.array([True, False, True, True])) == 12
    assert resolve_track(ref, IDS, POS, confirmed=np.zeros(4, bool)) is None
    assert resolve_track(ref, IDS[:0], POS[:0]) is None


def test_resolve_bearing():
    east = BearingTrack(bearing_deg=0.0, tol_deg=45.0)
    assert resolve_track(east, IDS, POS, center_m=(3000.0, 3000.0)) == 4
    west = BearingTrack(bearing_deg=-179.0, tol_deg=30.0)  # wraps around +-180
    assert resolve_track(west, IDS, POS, center_m=(3000.0, 3000.0)) in (9, 12)
    north = BearingTrack(bearing_deg=90.0, tol_deg=10.0)
    assert resolve_track(north, IDS, POS, center_m=(3000.0, 3000.0)) is None
    south = BearingTrack(bearing_deg=270.0, tol_deg=5.0)
    assert resolve_track(south, IDS, POS, center_m=(3000.0, 3000.0)) == 15


# -- scripts ---------------------------------------------------------------------------------


SCRIPT = """
# a comment
takeover 1            # no stamp yet: at once
@10 vel 1 1 90
    goto 2 100 200    # same stamp as above
@T=12.5s demo start
@20 release 1
"""


def test_script_timeline():
    s = ScriptSource(SCRIPT, "x.cuas", n_drones=2)
    assert [c.kind for c in s.poll(1, 1.0)] == ["takeover"]
    assert s.poll(9, 9.0) == []
    assert [c.kind for c in s.poll(10, 10.0)] == ["vel", "goto"]
    assert s.poll(12, 12.0) == []
    assert [c.kind for c in s.poll(13, 13.0)] == ["demo"]
    assert not s.finished
    assert [c.kind for c in s.poll(50, 50.0)] == ["release"]  # late polls catch up, in order
    assert s.finished and s.poll(60, 60.0) == []


@pytest.mark.parametrize(
    "text, words",
    [
        ("@10 fly 1", "x.cuas:1: unknown command"),
        ("status\n@ten status", "x.cuas:2: bad stamp"),
        ("@10", "a stamp without a command"),
        ("@T=3 status", "bad stamp"),
        ("takeover 3", "no drone 3"),
    ],
)
def test_bad_script_fails_on_load(text, words):
    with pytest.raises(UserError, match=words):
        ScriptSource(text, "x.cuas", n_drones=2)


def test_script_drones_checked_once_known():
    s = ScriptSource("@5 takeover 4", "x.cuas")
    s.check_drones(5)
    with pytest.raises(UserError, match="x.cuas:1: no drone 4"):
        s.check_drones(3)


def test_load_shipped_and_file(tmp_path):
    assert "decoy-operator" in shipped_scripts()
    s = ScriptSource.load("decoy-operator", n_drones=5)
    assert s.name == "decoy-operator.cuas" and len(s.lines) > 5
    assert any(isinstance(l.command, O.Assign) and isinstance(l.command.target, BearingTrack) for l in s.lines)
    f = tmp_path / "mine.cuas"
    f.write_text("@3 pause\n")
    assert [c.kind for c in ScriptSource.load(f).poll(3, 3.0)] == ["pause"]
    with pytest.raises(UserError, match="no script 'nope'.*decoy-operator"):
        ScriptSource.load("nope")


# -- line sources ----------------------------------------------------------------------------


def _poll_until(src, n, timeout=5.0):
    got, deadline = [], time.monotonic() + timeout
    while len(got) < n and time.monotonic() < deadline:
        got += src.poll(0, 0.0)
        time.sleep(0.01)
    return got


def test_piped_lines():
    r, w = os.pipe()
    reader, out = os.fdopen(r, "r"), io.StringIO()
    src = C.LineSource(reader, n_drones=3, out=out)
    t0 = time.perf_counter()
    assert src.poll(1, 1.0) == []  # nothing typed: returns without waiting out its 1 s
    assert time.perf_counter() - t0 < 0.5
    os.write(w, b"takeover 1\nwarp 9\nhelp goto\n\nvel 1 2 0\nvel 1 0.3 45\n")
    got = _poll_until(src, 2)
    assert got == [O.Takeover(drone=1), O.Vel(drone=1, speed_ratio=0.3, angle_deg=45.0)]
    text = out.getvalue().splitlines()
    assert text[0].startswith("? unknown command 'warp'")
    assert text[1].startswith("goto D X Y")
    assert text[2].startswith("? SPEED_RATIO must be in [0, 1]")
    os.close(w)
    assert src.eof.wait(5)
    src.close()


@pytest.mark.timing
def test_a_poll_with_nothing_typed_returns_at_once():
    r, w = os.pipe()
    src = C.LineSource(os.fdopen(r, "r"), n_drones=3, out=io.StringIO())
    t0 = time.perf_counter()
    assert src.poll(1, 1.0) == []
    assert time.perf_counter() - t0 < 0.05
    os.close(w)
    assert src.eof.wait(5)
    src.close()


CHILD = textwrap.dedent(
    """
    import sys, time
    from gcs.console import open_sources
    src = open_sources(console=True, n_drones=2)
    print("ready", flush=True)
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline:
        for c in src.poll(0, 0.0):
            print("GOT", c.kind, c.drone, flush=True)
            if c.kind == "quit":
                sys.exit(0)
        time.sleep(0.02)
    sys.exit(3)
    """
)


@pytest.mark.integration
def test_interactive_terminal():
    """In a pseudo-terminal (what a plain terminal or tmux gives): a prompt, input() line editing."""
    master, slave = pty.openpty()
    proc = subprocess.Popen([sys.executable, "-c", CHILD], stdin=slave, stdout=slave, stderr=slave, close_fds=True)
    os.close(slave)
    buf = b""

    def read_until(token: bytes, timeout: float = 10.0) -> bytes:
        nonlocal buf
        deadline = time.monotonic() + timeout
        while token not in buf and time.monotonic() < deadline:
            ready, _, _ = select.select([master], [], [], 0.1)
            if ready:
                try:
                    buf += os.read(master, 4096)
                except OSError:
                    break
        return buf

    try:
        assert b"cuas> " in read_until(b"cuas> ")
        os.write(master, b"takeover 2\r")
        assert b"GOT takeover 2" in read_until(b"GOT takeover 2")
        os.write(master, b"takeover 7\r")
        assert b"no drone 7" in read_until(b"no drone 7")
        os.write(master, b"quit\r")
        assert b"GOT quit" in read_until(b"GOT quit")
        assert proc.wait(timeout=10) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        os.close(master)


def test_sources_together():
    r, w = os.pipe()
    line = C.LineSource(os.fdopen(r, "r"), n_drones=2, out=io.StringIO())
    both = C.Sources([ScriptSource("@2 pause", "s"), line])
    os.write(w, b"resume\n")
    time.sleep(0.2)
    assert [c.kind for c in both.poll(2, 2.0)] == ["pause", "resume"]
    os.close(w)
    both.close()


def test_open_sources_script_only():
    src = C.open_sources(script="decoy-operator")
    assert len(src.sources) == 1 and isinstance(src.sources[0], ScriptSource)
    src.set_drones(5)
    with pytest.raises(UserError, match="no drone 5"):
        src.set_drones(4)


def test_line_source_learns_the_number_of_drones():
    r, w = os.pipe()
    out = io.StringIO()
    src = C.LineSource(os.fdopen(r, "r"), out=out)
    src.set_drones(2)
    os.write(w, b"takeover 3\ntakeover 2\n")
    assert _poll_until(src, 1) == [O.Takeover(drone=2)]
    assert "no drone 3" in out.getvalue()
    os.close(w)
    src.close()


# -- printouts -------------------------------------------------------------------------------


def test_format_status_and_tracks():
    text = C.format_status(
        12,
        12.0,
        np.array([[3000.0, 3000.0], [2500.0, 2900.0]]),
        np.array([True, False]),
        controller=["operator", "ai"],
        target=np.array([7, -1]),
        paused=True,
    )
    lines = text.splitlines()
    assert lines[0].startswith("tick 12") and "PAUSED" in lines[0] and "1 up" in lines[0]
    assert "D1" in lines[1] and "operator" in lines[1] and "track 7" in lines[1]
    assert "down" in lines[2]
    t = C.format_tracks(
        IDS,
        POS,
        payload=np.array([3, 1, -1, 0]),
        confirmed=np.array([True, True, False, True]),
        vel_m_s=np.zeros((4, 2)),
    )
    rows = t.splitlines()
    assert rows[0].startswith("4 tracks") and len(rows) == 5
    assert "T9" in rows[1] and "unknown" in rows[1]  # nearest the area first
    assert any("T4" in r and "dangerous" in r and "    4 deg" in r for r in rows)
    assert C.format_tracks(np.zeros(0), np.zeros((0, 2))) == "no tracks"


# -- standing orders and the shipped decoy script, applied on truth ------------------------------


def _run_decoy(seed: int, script: ScriptSource | None) -> tuple[str, bool]:
    """The script through ``StandingOrders`` on perfect tracks (the living enemies, id = index).

    Each drone flies pure pursuit at its target: the operator's designation when it resolves,
    else the closest enemy (the ``closest`` tactic); where the operator flies it, its motion.
    """
    w = World(load_scenario("decoy"), seed=seed)
    p, n = w.params, w.n_allies
    orders = StandingOrders(n)
    while w.alive:
        e, a = w.enemies, w.allies
        ids = np.flatnonzero(e.functional & (e.launch_tick <= w.tick))
        for c in script.poll(w.tick, w.t_s) if script else []:
            orders.apply(c, a.pos_m)
        op_target = orders.targets(ids, e.pos_m[ids], center_m=p.p_ra_m)
        op_motion, flown = orders.motion(a.pos_m, p.v_sr_max_m_s, p.dt_s)
        act = AllyActions.hold(n, w.n_gr)
        for i in range(n):
            if ids.size == 0:
                break
            tid = op_target[i] if op_target[i] >= 0 else ids[np.argmin(np.hypot(*(e.pos_m[ids] - a.pos_m[i]).T))]
            v = e.pos_m[tid] - a.pos_m[i]
            d = float(np.hypot(*v))
            act.move_angle_rad[i] = math.atan2(v[1], v[0])
            act.speed_ratio[i] = min(1.0, d / p.v_sr_max_m_s)
            act.spoof[i] = act.jam[i] = d <= p.r_n_m
        act.speed_ratio[flown], act.move_angle_rad[flown] = op_motion[flown, 0], op_motion[flown, 1]
        act.spoof[flown] = act.jam[flown] = False
        w.step(act)
    threat_alive = bool(w.enemies.functional[w.enemies.role == 0].any())
    return w.outcome, threat_alive


def test_standing_orders():
    o = StandingOrders(3)
    pos = np.array([[0.0, 0.0], [100.0, 0.0], [0.0, 100.0]])
    assert o.apply(O.parse_command("takeover 1"), pos) and o.apply(O.parse_command("goto 2 100 50"), pos)
    assert o.apply(O.parse_command("vel 3 0.5 90"), pos) and not o.apply(O.parse_command("fire 1 jam"), pos)
    motion, flown = o.motion(pos, 10.0, 1.0)
    assert flown.all()
    np.testing.assert_allclose(motion, [[0.0, 0.0], [1.0, math.pi / 2], [0.5, math.pi / 2]], atol=1e-12)
    o.apply(O.parse_command("assign 2 nearest 0 0"), pos)  # ends the goto: the drone layer flies
    assert o.flown.tolist() == [True, False, True]
    ids, tpos = np.array([5, 6]), np.array([[10.0, 0.0], [500.0, 0.0]])
    assert o.targets(ids, tpos).tolist() == [-1, 5, -1]
    tpos = np.array([[900.0, 0.0], [1.0, 0.0]])  # track 6 is now nearer the point: the lock holds
    assert o.targets(ids, tpos).tolist() == [-1, 5, -1]
    assert o.targets(ids[1:], tpos[1:]).tolist() == [-1, 6, -1]  # 5 is gone: resolved again
    assert o.targets(ids[:0], tpos[:0]).tolist() == [-1, -1, -1]
    o.apply(O.parse_command("release 2"), pos)
    o.apply(O.parse_command("release 1"), pos)
    assert not o.designated.any() and o.flown.tolist() == [False, False, True]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_decoy_operator_script_defeats_the_attack_on_truth(seed):
    outcome, threat_alive = _run_decoy(seed, None)
    assert outcome == "defeat" and threat_alive  # the closest tactic alone is drawn off
    outcome, threat_alive = _run_decoy(seed, ScriptSource.load("decoy-operator", n_drones=5))
    assert outcome == "success" and not threat_alive


@pytest.mark.parametrize("observation", ["truth", "tracks"])
def test_decoy_operator_script_with_the_decision_stack(observation):
    """The script through the real stack: tracker (or truth), closest tactic, heuristic drone layer."""
    pytest.importorskip("policies.stack")
    from policies.experts import Heuristic
    from policies.rollout import Observer
    from policies.stack import DecisionStack
    from sim_vehicles.inproc import InprocLink

    sc = load_scenario("decoy")
    p = sc.params
    outcomes = []
    for script in (None, ScriptSource.load("decoy-operator")):
        link = InprocLink(sc)
        stack = DecisionStack(p, Heuristic(p.v_sr_max_m_s, p.dt_s), tactic="closest")
        obs = Observer(observation, link, sc)
        tick = link.reset(0)
        stack.reset()
        obs.reset()
        orders = StandingOrders(len(tick.allies))
        if script is not None:
            script.set_drones(len(tick.allies))
        while not tick.status.done:
            tracks = obs(tick)
            if script is not None:
                for c in script.poll(tick.status.tick, tick.t_s):
                    orders.apply(c, tick.allies.pos_m)
                live = stack.live_tracks(tracks)  # not the tracks already assessed destroyed
                orders.to_supervisor(
                    stack.supervisor,
                    live.ids,
                    live.pos_m,
                    tick.allies.pos_m,
                    v_max_m_s=p.v_sr_max_m_s,
                    dt_s=p.dt_s,
                    center_m=p.p_ra_m,
                )
            actions, _ = stack.act(tick, tracks)
            tick = link.step(actions)
        outcomes.append(tick.status.outcome)
    assert outcomes == ["defeat", "success"]
