"""The ground station learns its fleet from the link (real swarms, real sockets, loopback).

``cuas gcs`` is started without ``--scenario``: the drones, the scenario and the seed are the
swarm's, whichever process starts first; a ``--scenario`` that is not the swarm's is one line and
exit 2; a GCS that joins a running swarm flies at what is there (no ghost of an older trial); a
swarm restarted under a running GCS ends the trial as ``interrupted`` and the GCS takes the new
one over; a second swarm sending to the same port is ignored while the first runs.
"""

from __future__ import annotations

import json
import socket
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from gcs.app.station import Crew, Station, StationConfig
from gcs.link.mavlink import MavlinkLink
from tests.gcs._live import SwarmProcess
from tests.gcs.conftest import free_udp_port

GCS = [sys.executable, "-m", "gcs", "gcs"]


def free_port() -> int:
    return free_udp_port()  # outside the ephemeral range: no swarm endpoint can take it meanwhile


def gcs_proc(port: int, *extra: str) -> subprocess.Popen:
    return subprocess.Popen(
        [*GCS, "--listen", f"127.0.0.1:{port}", "--connect-timeout", "30", "--json", *extra],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        stdin=subprocess.DEVNULL,
    )


def finish(proc: subprocess.Popen, timeout_s: float = 60.0) -> tuple[int, dict | None, str]:
    try:
        out, err = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        raise AssertionError(f"cuas gcs did not end within {timeout_s} s:\n{err[-2000:]}") from None
    return proc.returncode, (json.loads(out) if out.strip() else None), err


@pytest.mark.parametrize(
    "scenario,seed,gcs_first",
    [
        ("decoy", 0, False),
        pytest.param("decoy", 3, True, marks=pytest.mark.slow),
        pytest.param("default", 3, False, marks=pytest.mark.slow),
        ("overloaded", 0, True),
    ],
)
def test_gcs_flies_the_swarms_fleet(tmp_path: Path, scenario: str, seed: int, gcs_first: bool) -> None:
    port = free_port()
    record = tmp_path / "rec"
    args = ("--max-ticks", "8", "--record", str(record), "--tactic", "closest", "--policy", "pretrained")
    gcs = gcs_proc(port, *args) if gcs_first else None
    if gcs_first:
        time.sleep(1.0)
    with SwarmProcess(scenario, port, seed=seed, lockstep=False, speedup=10.0) as swarm:
        n_swarm = len(swarm.ready["allies"])
        gcs = gcs or gcs_proc(port, *args)
        code, res, err = finish(gcs)
    assert code == 0, err
    assert "Traceback" not in err
    assert res["scenario"] == scenario and res["allies"] == n_swarm, res
    assert res["seed"] == seed  # without --seed: the swarm's
    assert res["outcome"] == "stopped" and res["ticks"] >= 8
    assert 0 < res["loop_ms_p50"] <= res["loop_ms_p99"] <= res["loop_ms_max"]  # --json reports the loop latency
    assert "restarted" not in err and "link back" not in err, err
    assert f"-{scenario}-s{seed}-" in Path(res["tlog"]).name
    with sqlite3.connect(record / "trials.sqlite") as con:
        (info,) = con.execute("SELECT info FROM trials").fetchone()
        (n_ids,) = con.execute("SELECT COUNT(DISTINCT drone) FROM samples").fetchone()
    assert json.loads(info)["allies"] == n_swarm
    assert n_ids <= n_swarm


def test_a_scenario_that_is_not_the_swarms_is_one_line_and_exit_2(tmp_path: Path) -> None:
    port = free_port()
    with SwarmProcess("decoy", port, seed=0, lockstep=False, speedup=10.0):
        code, res, err = finish(gcs_proc(port, "--scenario", "overloaded", "--record", str(tmp_path / "rec")))
        code_ok, res_ok, err_ok = finish(gcs_proc(port, "--scenario", "decoy", "--max-ticks", "3", "--no-record"))
    assert code == 2 and res is None
    lines = [ln for ln in err.splitlines() if "overloaded" in ln]
    assert len(lines) == 1 and "runs decoy" in lines[0], err
    assert "Traceback" not in err
    assert not (tmp_path / "rec").exists()  # nothing created by a failed start
    assert code_ok == 0 and res_ok["scenario"] == "decoy", err_ok


class Watched(Station):
    """A station that keeps what it believed at every tick."""

    def __init__(self, link, scenario, config) -> None:
        super().__init__(link, Crew(link, scenario), config)
        self.seen: list[tuple[int, np.ndarray]] = []

    def after_act(self, tick, tracks, actions, decision):
        actions = super().after_act(tick, tracks, actions, decision)
        self.seen.append((int(tick.status.tick), self.tracks.pos_m.copy()))
        return actions


def test_a_gcs_joining_a_running_swarm_tracks_the_new_trial_not_ghosts() -> None:
    port = free_port()
    with SwarmProcess("decoy", port, seed=0, lockstep=False, speedup=10.0):
        time.sleep(5.0)  # the swarm's own trial has run ~50 ticks: its datagrams wait at the port
        link = MavlinkLink(None, listen=("127.0.0.1", port), quiet=True, connect_timeout_s=20.0)
        try:
            info = link.wait_for_swarm()
            st = Watched(link, info.scenario, StationConfig(record=None, status=False, max_ticks=60))
            res = st.run_trial(0)
        finally:
            link.close()
    assert res.outcome == "stopped" and res.allies == 5
    ticks = [k for k, _ in st.seen]
    assert ticks[0] == 1 and ticks == sorted(ticks)  # the reset's trial from its first tick, never an old one
    late = [p for k, p in st.seen if k >= 50 and len(p)]
    early = [p for k, p in st.seen if 10 <= k <= 14 and len(p)]
    assert early and late
    # the enemies fly 5 m/s and more: ~200 m between tick 14 and tick 55; ghosts would stand still
    e, k = early[-1], late[-1]
    d = np.hypot(k[:, None, 0] - e[None, :, 0], k[:, None, 1] - e[None, :, 1])  # (late tracks, early tracks)
    assert d.min(axis=1).max() > 100.0, d


def test_a_restarted_swarm_interrupts_the_trial_and_the_gcs_takes_the_new_one(tmp_path: Path) -> None:
    port = free_port()
    record = tmp_path / "rec"
    gcs = gcs_proc(port, "--max-ticks", "30", "--record", str(record))
    a = SwarmProcess("decoy", port, seed=0, lockstep=False, speedup=5.0)
    try:
        time.sleep(6.0)  # the GCS has connected and flies decoy
        a.kill()
        with SwarmProcess("overloaded", port, seed=5, lockstep=False, speedup=10.0):
            code, res, err = finish(gcs, 90.0)
    finally:
        a.kill()
    assert code == 0, err
    assert "Traceback" not in err
    assert res["outcomes"] == ["interrupted", "stopped"], res
    first, second = res["trials"]
    assert (first["scenario"], first["allies"]) == ("decoy", 5)
    assert (second["scenario"], second["allies"], second["seed"]) == ("overloaded", 50, 5)
    assert "another swarm" in first["interrupted_by"]
    with sqlite3.connect(record / "trials.sqlite") as con:
        rows = con.execute("SELECT scenario, outcome FROM trials ORDER BY id").fetchall()
    assert rows == [("decoy", "interrupted"), ("overloaded", "stopped")]


def test_a_second_swarm_on_the_same_port_is_ignored_while_the_first_runs() -> None:
    port = free_port()
    with SwarmProcess("decoy", port, seed=0, lockstep=False, speedup=10.0):
        gcs = gcs_proc(port, "--max-ticks", "60", "--no-record")
        time.sleep(4.0)
        with SwarmProcess("default", port, seed=9, lockstep=False, speedup=10.0):
            code, res, err = finish(gcs)
    assert code == 0, err
    assert res["outcome"] == "stopped" and res["scenario"] == "decoy" and res["allies"] == 5, res
    assert "another address speaks for" in err  # said once, counted
    assert "link lost" not in err and "Traceback" not in err


def test_lockstep_a_restarted_swarm_interrupts_the_trial_then_a_reset_plays_the_new_one() -> None:
    port = free_port()
    a = SwarmProcess("decoy", port, seed=0)
    swarms = [a]
    link = MavlinkLink(None, listen=("127.0.0.1", port), quiet=True, connect_timeout_s=20.0)
    try:
        info = link.wait_for_swarm()
        assert not info.realtime

        class Restart(Station):
            def before_act(self, tick, tracks):
                if tick.status.tick == 20 and len(swarms) == 1:
                    a.kill()
                    swarms.append(SwarmProcess("overloaded", port, seed=5))
                super().before_act(tick, tracks)

        st = Restart(link, Crew(link, info.scenario), StationConfig(record=None, status=False, max_ticks=40))
        first = st.run_trial(0)
        second = st.run_trial(1)
    finally:
        link.close()
        for s in swarms:
            s.kill()
    assert (first.outcome, first.scenario, first.allies) == ("interrupted", "decoy", 5)
    assert 19 <= first.ticks <= 20
    assert (second.outcome, second.scenario, second.allies, second.clock) == ("stopped", "overloaded", 50, "lockstep")


def test_the_swarm_announces_exactly_its_scenario() -> None:
    """What crosses the wire is the scenario, every parameter: the link rebuilds an equal one."""
    from sim_vehicles.scenario import load_scenario

    port = free_port()
    with SwarmProcess("overloaded", port, seed=7, lockstep=False, speedup=1.0) as s:
        link = MavlinkLink(None, listen=("127.0.0.1", port), quiet=True, connect_timeout_s=20.0)
        try:
            info = link.wait_for_swarm()
        finally:
            link.close()
    assert info.scenario == load_scenario("overloaded")
    assert (info.seed, info.n_allies, info.n_sensors, info.speedup) == (7, len(s.ready["allies"]), 1, 1.0)
    assert info.address[1] == s.ready["clock"]


def test_a_vehicle_that_is_not_the_swarms_is_ignored_and_said_once(capsys) -> None:
    """A stray MAVLink vehicle (sysid 7, heartbeats and positions) sends to the GCS port during a
    5-ally trial: it never becomes a drone of the station; one line says so; the trial goes on."""
    from sim_vehicles.protocol import codec

    port = free_port()
    stray = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    d = codec.dialect()
    mav = codec.make_mav(7, 1)
    hb = codec.pack(mav, d.MAVLink_heartbeat_message(2, 3, 128, 4, 4, 3))
    lpn = codec.pack(mav, d.MAVLink_local_position_ned_message(1000, 1.0, 2.0, 0.0, 0.0, 0.0, 0.0))
    with SwarmProcess("decoy", port, seed=0) as swarm:
        link = MavlinkLink(None, listen=("127.0.0.1", port), quiet=True, connect_timeout_s=20.0)
        try:
            info = link.wait_for_swarm()

            class Stray(Station):
                def before_act(self, tick, tracks):
                    stray.sendto(hb + lpn, ("127.0.0.1", port))
                    super().before_act(tick, tracks)

            st = Stray(link, Crew(link, info.scenario), StationConfig(record=None, status=False, max_ticks=30))
            res = st.run_trial(0)
        finally:
            link.close()
            stray.close()
    assert res.outcome == "stopped" and res.allies == 5 == len(swarm.ready["allies"])
    assert link.counters["packet from an unknown system"] >= 29
    err = capsys.readouterr().err
    said = [ln for ln in err.splitlines() if "unknown system" in ln]
    assert len(said) == 1 and "sysid 7" in said[0] and "allies 1..5" in said[0], err


@pytest.mark.parametrize("gcs_key", ["other", None])
def test_a_signing_key_mismatch_is_named_in_the_error(tmp_path: Path, gcs_key: str | None) -> None:
    """A swarm signing with one key, a GCS with another (or none): the one-line error says
    --signing-key, not only 'no swarm heard' or 'not answering'."""
    port = free_port()
    (tmp_path / "swarm.key").write_bytes(bytes(range(32)))
    (tmp_path / "other.key").write_bytes(bytes(range(1, 33)))
    extra = ("--signing-key", str(tmp_path / f"{gcs_key}.key")) if gcs_key else ()
    with SwarmProcess("decoy", port, seed=0, extra=("--signing-key", str(tmp_path / "swarm.key"))):
        code, res, err = finish(gcs_proc(port, "--connect-timeout", "3", "--no-record", *extra), 60.0)
    assert code == 2 and res is None
    lines = [ln for ln in err.splitlines() if ln.startswith("cuas gcs: error:")]
    assert len(lines) == 1 and "--signing-key" in lines[0], err
    assert "Traceback" not in err


@pytest.mark.parametrize("scenario,max_ticks", [("decoy", 60), ("overloaded", 40)])
def test_real_time_through_10_percent_loss_every_tick_goes_on(scenario: str, max_ticks: int) -> None:
    """A real-time swarm sends every datagram once: through a proxy dropping 10 % of them both
    ways, the station still gets nearly every tick (a lost message is the vehicle's last one) and
    the trial reaches --max-ticks; at 50 vs 100 a whole batch (~50 datagrams) almost never comes."""
    import threading

    from gcs.faults import FaultConfig, LossyProxy

    link = MavlinkLink(None, listen=("127.0.0.1", 0), quiet=True, connect_timeout_s=30.0)
    proxy = LossyProxy(link.address, FaultConfig(loss=0.1, seed=3), duration_s=120.0).start()
    watchdog = threading.Timer(90.0, link.close)  # a station starved of ticks waits for ever: end it
    watchdog.start()
    try:
        with SwarmProcess(scenario, proxy.listen[1], seed=0, lockstep=False, speedup=10.0):
            info = link.wait_for_swarm()
            st = Watched(link, info.scenario, StationConfig(record=None, status=False, max_ticks=max_ticks))
            res = st.run_trial(0)
    finally:
        watchdog.cancel()
        proxy.close()
        link.close()
    ticks = [k for k, _ in st.seen]
    assert res.outcome == "stopped" and res.allies == info.n_allies
    assert len(ticks) >= 0.8 * (ticks[-1] - ticks[0] + 1), ticks  # few ticks skipped
    assert link.patched_ticks > 0.2 * len(ticks)
    assert proxy.stats()["up"]["dropped"] > 0 and proxy.stats()["down"]["dropped"] > 0
