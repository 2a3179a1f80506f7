"""The real-time pair with an operator at the console, through a real pseudo-terminal, in real time.

``cuas swarm --speedup 2`` in a subprocess and ``cuas gcs --console`` under ``pexpect.spawn`` (so
stdin is a terminal: the ``cuas> `` prompt, line editing, the status every 10 s), on a free
loopback port, either started first. What the operator sees is checked against what the swarm
says it runs (its ``--json`` ready line: one port per ally) and against an independent pymavlink
client: a plain ``mavutil`` ``udpin`` connection on a port of its own that sends a HEARTBEAT
(an onboard controller's, not a GCS's, so that it never stands in for the GCS in the vehicles'
failsafe) to every ally's port. The swarm's endpoints answer whoever talks to them, so it gets
every ally's telemetry too, as a second ground station would.

The operator session: ``status`` lists exactly the swarm's drones (sysids, count, positions);
``takeover 3`` makes drone 3 the operator's; ``vel 3 1.0 A`` (A = north in the console's
heading convention, read from its ``help vel``) flies it north at top speed in the swarm's
telemetry; ``release 3`` gives it back; ``quit`` exits 0 with the trial recorded (scenario,
seed, the four interventions) in the ``--record`` store.

``test_readme_realtime_pair`` runs the README tour's pair of lines as printed (``--speedup 10``,
``--tlog``, ``--viz``, ``--record runs/``), a free port in place of 14550.

Every wait is bounded (pexpect timeouts, deadlines), every process is stopped in a ``finally``.
"""

from __future__ import annotations

import io
import json
import os
import re
import select
import shlex
import signal
import subprocess
import threading
import time
from pathlib import Path

import pexpect
import pytest
from pymavlink import mavutil

from tests.gcs.conftest import free_udp_port
from tests.gcs.test_readme_tour import adapt, cuas_executable, tour_command

V_MAX_M_S = 10.0  # Table I: v_sr_max_m_s, the allies' top speed (speed ratio 1.0)
DT_MS = 1000  # Table I: dt_s, one tick of simulated time (the telemetry's time_boot_ms)
ALLIES = {"decoy": 5, "overloaded": 50}  # the scenarios' fixed fleets (default draws 3-6 per seed)
STATUS_RE = re.compile(r"tick (\d+)  t=([\d.]+)s  (\d+) drones, (\d+) up[^\r\n]*\r\n")  # then one line a drone
DRONE_LINE_RE = re.compile(r"  D\d+ [^\r\n]*\r\n")
DRONE_RE = re.compile(r"  D(\d+)\s+\(\s*(-?\d+),\s*(-?\d+)\)\s+(\S+)\s+(\S+)\s*(.*)")
PROMPT = "cuas> "


# -- the swarm, the observer, the console ----------------------------------------------------------


class Swarm:
    """``cuas swarm ... --json`` as a subprocess; ``ready`` is its first line (the endpoints' ports)."""

    def __init__(self, argv: list[str], cwd: Path, log: Path) -> None:
        self.log = open(log, "w+")
        self.proc = subprocess.Popen(
            argv, cwd=cwd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=self.log, text=True
        )
        deadline = time.monotonic() + 30.0
        line = ""
        while time.monotonic() < deadline and self.proc.poll() is None:
            if select.select([self.proc.stdout], [], [], 0.2)[0]:
                line = self.proc.stdout.readline()
                break
        if not line:
            self.stop()
            raise AssertionError(f"cuas swarm did not start: {self.stderr()[-1500:]}")
        self.ready = json.loads(line)
        assert self.ready["event"] == "ready"

    def stderr(self) -> str:
        self.log.flush()
        self.log.seek(0)
        return self.log.read()

    def stop(self) -> int | None:
        """SIGTERM (a normal end: it closes its tlog, prints its counts, exits 0), then SIGKILL if it lingers."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(10.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10.0)
        if self.proc.stdout is not None:
            self.proc.stdout.close()
        self.log.close()
        return self.proc.returncode


class Observer:
    """An independent pymavlink client, a peer of every ally endpoint (``ports[i]``: sysid i + 1).

    A daemon thread reads (bounded: at most ``max_s`` of wall time, stopped by ``close``) every
    ally's HEARTBEAT and LOCAL_POSITION_NED, and says hello again every second (the swarm drops a
    peer it has not heard for 10 s)."""

    def __init__(self, ports: list[int], max_s: float = 150.0) -> None:
        self.ports = list(ports)
        self.port = free_udp_port()
        # MAVLink 2 from the first packet (the swarm takes nothing else): what mavutil switches to
        # by itself once it has heard a MAVLink 2 packet, but this client speaks first
        before = os.environ.get("MAVLINK20")
        os.environ["MAVLINK20"] = "1"
        try:
            self.conn = mavutil.mavlink_connection(
                f"udpin:127.0.0.1:{self.port}", source_system=254, source_component=191, dialect="common"
            )
        finally:
            if before is None:
                del os.environ["MAVLINK20"]
            else:
                os.environ["MAVLINK20"] = before
        self.lock = threading.Lock()
        self.autopilots: dict[int, int] = {}  # sysid -> HEARTBEAT.autopilot
        self.lpn: dict[int, dict[int, tuple]] = {}  # sysid -> time_boot_ms -> (x north, y east, vx, vy), this trial
        self._stop = threading.Event()
        self._max_s = max_s
        self._thread = threading.Thread(target=self._run, name="observer", daemon=True)
        self._thread.start()

    def _hello(self) -> None:
        mav = self.conn.mav
        m = mav.heartbeat_encode(
            mavutil.mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
            mavutil.mavlink.MAV_AUTOPILOT_INVALID,
            0,
            0,
            mavutil.mavlink.MAV_STATE_ACTIVE,
        )
        buf = m.pack(mav)
        with self.lock:
            ports = list(self.ports)
        for port in ports:
            self.conn.port.sendto(buf, ("127.0.0.1", port))

    def _run(self) -> None:
        end = time.monotonic() + self._max_s
        hello = 0.0
        while not self._stop.is_set() and time.monotonic() < end:
            now = time.monotonic()
            if now >= hello:
                self._hello()
                hello = now + 1.0
            m = self.conn.recv_match(type=["HEARTBEAT", "LOCAL_POSITION_NED"], blocking=True, timeout=0.2)
            if m is None:
                continue
            s = m.get_srcSystem()
            with self.lock:
                if m.get_type() == "HEARTBEAT":
                    self.autopilots[s] = m.autopilot
                else:
                    track = self.lpn.setdefault(s, {})
                    if track and m.time_boot_ms < max(track):  # a reset: the clock starts again, a new world
                        track.clear()
                    track[m.time_boot_ms] = (m.x, m.y, m.vx, m.vy)

    def peer_of(self, ports: list[int]) -> None:
        """From now on say hello to these ports (and so get their telemetry)."""
        with self.lock:
            self.ports = list(ports)

    def heard(self) -> list[int]:
        """Every sysid heard so far, whatever it sent."""
        with self.lock:
            return sorted(set(self.autopilots) | set(self.lpn))

    def drones(self) -> list[int]:
        """The sysids that announced themselves as ArduPilot-like autopilots."""
        with self.lock:
            return sorted(s for s, ap in self.autopilots.items() if ap == mavutil.mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA)

    def track(self, sysid: int) -> list[tuple[int, tuple]]:
        with self.lock:
            return sorted(self.lpn.get(sysid, {}).items())

    def wait(self, what, timeout_s: float, why: str):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            got = what()
            if got:
                return got
            time.sleep(0.05)
        raise AssertionError(f"the observer: {why} within {timeout_s:g} s")

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5.0)
        self.conn.close()


class Console:
    """``cuas gcs --console`` on a pseudo-terminal; ``transcript`` is everything it wrote."""

    def __init__(self, argv: list[str], cwd: Path) -> None:
        self.transcript = io.StringIO()
        self.child = pexpect.spawn(
            argv[0],
            argv[1:],
            cwd=str(cwd),
            encoding="utf-8",
            codec_errors="replace",
            timeout=20,
            dimensions=(80, 240),
            env=dict(os.environ, MPLBACKEND="Agg"),
        )
        self.child.logfile_read = self.transcript

    def text(self) -> str:
        return self.transcript.getvalue()

    def expect(self, pattern, timeout: float = 20.0):
        try:
            self.child.expect(pattern, timeout=timeout)
        except (pexpect.TIMEOUT, pexpect.EOF) as exc:
            raise AssertionError(
                f"the console: no {pattern!r} within {timeout:g} s ({type(exc).__name__}); "
                f"it wrote:\n{self.text()[-4000:]}"
            ) from None
        return self.child.match

    def say(self, line: str) -> None:
        self.child.sendline(line)

    def status(self) -> dict:
        """``status``: the tick, the time and one row per drone, {sysid: (x, y, state, controller)}."""
        self.say("status")
        m = self.expect(STATUS_RE)
        tick, t_s, n = int(m.group(1)), float(m.group(2)), int(m.group(3))
        rows = {}
        for _ in range(n):  # the reply is one write: its n lines follow the header
            line = self.expect(DRONE_LINE_RE, 5.0).group(0)
            d = DRONE_RE.match(line)
            assert d, line
            rows[int(d.group(1))] = (float(d.group(2)), float(d.group(3)), d.group(4), d.group(5))
        assert len(rows) == n, rows
        return {"tick": tick, "t_s": t_s, "n": n, "drones": rows}

    def close(self) -> None:
        if self.child.isalive():
            self.child.close(force=True)


def cuas(*args: str, cwd: Path) -> dict:
    r = subprocess.run(
        [cuas_executable(), *args, "--json"],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=60,
        stdin=subprocess.DEVNULL,
    )
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def wait_status(console: Console, until, timeout_s: float, why: str) -> dict:
    """``status`` every half second until ``until(status)`` holds (bounded)."""
    deadline = time.monotonic() + timeout_s
    st = None
    while time.monotonic() < deadline:
        st = console.status()
        if until(st):
            return st
        time.sleep(0.5)
    raise AssertionError(f"{why} within {timeout_s:g} s; last status: {st}")


# -- the operator session ----------------------------------------------------------------------------


def operator_session(console: Console, swarm: Swarm, obs: Observer, *, scenario: str, seed: int, record: Path) -> None:
    ports = swarm.ready["allies"]
    n = len(ports)  # the swarm's own count, from the line it prints at start
    assert swarm.ready["scenario"] == scenario and n == ALLIES.get(scenario, n), swarm.ready
    # the independent client: a peer of drone 3's endpoint alone first (what it hears is drone 3
    # and nothing else), then of every ally's: it hears the swarm's allies, no more, no fewer
    obs.wait(lambda: obs.track(3), 10.0, "drone 3's telemetry at the port the swarm printed for it")
    assert obs.heard() == [3], obs.heard()
    obs.peer_of(ports)
    seen = obs.wait(lambda: obs.drones() if len(obs.drones()) >= n else None, 15.0, f"{n} autopilots heard")
    assert seen == list(range(1, n + 1))

    # the heading convention, from the console's own help: ANGLE_DEG counter-clockwise from east
    console.say("help vel")
    help_line = console.expect(r"vel D SPEED_RATIO ANGLE_DEG[^\r\n]*").group(0)
    assert "CCW from east" in help_line, help_line
    north = 90  # counter-clockwise from east: 90 degrees is north (+y local, +x NED)

    # status: exactly the swarm's drones, where the swarm says they are, at a tick the observer heard
    # from every drone (it became their peer a moment ago; the GCS may have reset the swarm meanwhile)
    def heard_all():  # [the first time every drone was heard this trial] (a list: time 0 is a time)
        tracks = [obs.track(s) for s in range(1, n + 1)]
        return [max(tr[0][0] for tr in tracks)] if all(tracks) else None

    (since_ms,) = obs.wait(heard_all, 10.0, "every drone's telemetry")
    st = wait_status(
        console,
        lambda s: s["t_s"] * 1000 >= since_ms and all(r[2] == "ok" for r in s["drones"].values()),
        20.0,
        "every drone up in status",
    )
    assert st["n"] == n and sorted(st["drones"]) == list(range(1, n + 1)), st
    ms = int(round(st["t_s"] * 1000))
    for s, (x, y, _, _) in st["drones"].items():
        at = obs.wait(lambda s=s: dict(obs.track(s)).get(ms), 3.0, f"drone {s} at t={ms} ms ({obs.track(s)[-3:]})")
        assert abs(at[0] - y) <= 1.0 and abs(at[1] - x) <= 1.0, (s, (x, y), at)  # NED: x north, y east

    console.say("takeover 3")
    wait_status(console, lambda s: s["drones"][3][3] == "operator", 10.0, "drone 3 the operator's")

    # vel 3 1.0 north: drone 3 flies north at top speed in the swarm's own telemetry
    t_cmd = obs.track(3)[-1][0]
    console.say(f"vel 3 1.0 {north}")
    # the GCS applies it at its next tick, whose setpoint moves the drone at the swarm's tick after
    settle_ms = 3 * DT_MS
    want = 4  # ticks of flight to look at

    def flight():
        tr = [p for p in obs.track(3) if p[0] >= t_cmd + settle_ms]
        return tr if len(tr) > want else None

    flown = obs.wait(flight, 15.0, "drone 3's flight after vel")
    (t0, a), (t1, b) = flown[0], flown[-1]
    north_m, east_m = b[0] - a[0], b[1] - a[1]
    assert north_m >= 0.9 * V_MAX_M_S * (t1 - t0) / 1000.0, (north_m, east_m, flown)
    assert abs(east_m) <= 0.05 * north_m, (north_m, east_m, flown)
    for _, (_, _, vx, vy) in flown:
        assert abs(vx - V_MAX_M_S) <= 0.5 and abs(vy) <= 0.5, flown
    st = console.status()
    assert st["drones"][3][3] == "operator", st

    console.say("release 3")
    st = wait_status(console, lambda s: s["drones"][3][3] != "operator", 10.0, "drone 3 released")
    assert st["n"] == n and st["drones"][3][3] in ("ai", "expert"), st

    console.say("quit")
    console.expect(r"aborted after (\d+) ticks[^\r\n]*4 operator interventions", 30.0)
    console.expect(pexpect.EOF, 30.0)
    console.child.close()
    assert console.child.exitstatus == 0, (console.child.exitstatus, console.child.signalstatus, console.text()[-3000:])
    text = console.text()
    assert "Traceback" not in text, text[-3000:]
    assert not re.search(rf"\bD{n + 1}\b", text), text[-3000:]  # never a drone the swarm does not have

    trials = cuas("trials", "list", "--record", str(record), cwd=record.parent)["trials"]
    assert len(trials) == 1, trials
    t = trials[0]
    assert t["scenario"] == scenario and t["seed"] == seed and t["outcome"] == "aborted", t
    assert t["interventions"] == 4 and t["ticks"] > 0 and t["info"]["allies"] == n, t
    show = cuas("trials", "show", str(t["id"]), "--record", str(record), cwd=record.parent)
    assert [(i["kind"], i["drone"]) for i in show["interventions"]] == [
        ("takeover", 3),
        ("vel", 3),
        ("release", 3),
        ("quit", None),
    ], show["interventions"]
    assert show["samples"].get("operator", 0) > 0, show["samples"]


CASES = [  # scenario, seed, which process starts first
    pytest.param("decoy", 0, "swarm", id="decoy-s0-swarm-first", marks=pytest.mark.slow),
    pytest.param("decoy", 3, "gcs", id="decoy-s3-gcs-first"),
    pytest.param("default", 3, "swarm", id="default-s3-swarm-first"),
    pytest.param("overloaded", 0, "gcs", id="overloaded-s0-gcs-first", marks=pytest.mark.slow),
]


@pytest.mark.parametrize("scenario,seed,first", CASES)
def test_operator_at_the_console(tmp_path, scenario, seed, first):
    port = free_udp_port()
    record = tmp_path / "rec"
    exe = cuas_executable()
    swarm_argv = [
        exe,
        "swarm",
        "--scenario",
        scenario,
        "--seed",
        str(seed),
        "--speedup",
        "2",
        "--gcs",
        f"127.0.0.1:{port}",
        "--json",
    ]
    gcs_argv = [
        exe,
        "gcs",
        "--tactic",
        "closest",
        "--policy",
        "pretrained",
        "--console",
        "--listen",
        f"127.0.0.1:{port}",
        "--record",
        str(record),
    ]
    swarm = console = obs = None
    try:
        if first == "gcs":
            console = Console(gcs_argv, tmp_path)
            console.expect(r"listening on 127\.0\.0\.1:\d+")  # no swarm yet
        swarm = Swarm(swarm_argv, tmp_path, tmp_path / "swarm.log")
        obs = Observer([swarm.ready["allies"][2]])
        if console is None:
            console = Console(gcs_argv, tmp_path)
        console.expect(PROMPT)
        operator_session(console, swarm, obs, scenario=scenario, seed=seed, record=record)
        assert swarm.proc.poll() is None, swarm.stderr()[-2000:]  # the GCS quit, the swarm runs on
    finally:
        if console is not None:
            console.close()
        if obs is not None:
            obs.close()
        if swarm is not None:
            swarm.stop()


def test_readme_realtime_pair(tmp_path):
    """The tour's pair as printed (``--gcs 127.0.0.1:14550`` and the GCS's default listen port
    replaced by a free port), with the same operator session; then the tlog the swarm wrote."""
    port = free_udp_port()
    swarm_line = tour_command("cuas swarm ")
    gcs_line = tour_command("cuas gcs ")
    swarm_argv = adapt(swarm_line, values={"--gcs": f"127.0.0.1:{port}"}, extra=("--json",))
    gcs_argv = adapt(gcs_line, extra=("--listen", f"127.0.0.1:{port}"))
    sargs = shlex.split(swarm_line)
    scenario, seed = sargs[sargs.index("--scenario") + 1], int(sargs[sargs.index("--seed") + 1])
    (tmp_path / "out").mkdir()
    swarm = console = obs = None
    rc = None
    try:
        swarm = Swarm(swarm_argv, tmp_path, tmp_path / "swarm.log")
        obs = Observer([swarm.ready["allies"][2]])
        console = Console(gcs_argv, tmp_path)
        console.expect(PROMPT)
        url = console.expect(r"viewer: (http://127\.0\.0\.1:\d+\S*)").group(1)  # --viz: the meshcat URL
        assert "127.0.0.1" in url
        operator_session(console, swarm, obs, scenario=scenario, seed=seed, record=tmp_path / "runs")
    finally:
        if console is not None:
            console.close()
        if obs is not None:
            obs.close()
        if swarm is not None:
            rc = swarm.stop()
    assert rc == 0
    # --tlog out/blue.tlog: the blue link as pymavlink reads it, every ally in it
    tlog = mavutil.mavlink_connection(str(tmp_path / "out" / "blue.tlog"), dialect="common")
    systems = set()
    try:
        for _ in range(200_000):
            m = tlog.recv_match(type=["HEARTBEAT", "LOCAL_POSITION_NED"])
            if m is None:
                break
            systems.add(m.get_srcSystem())
    finally:
        tlog.close()
    n = len(swarm.ready["allies"])
    assert set(range(1, n + 1)) <= systems, systems
