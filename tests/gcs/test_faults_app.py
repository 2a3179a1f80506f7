"""Processes killed mid-trial: the swarm, the ground station, the training. Loopback only, bounded.

- Swarm killed (SIGKILL) mid-trial: the GCS link marks every ally lost within 3 s, keeps
  running, and accepts the swarm when it comes back (a new trial plays to its end).
- Training killed (SIGKILL) mid-run: ``cuas train --resume`` continues from the last checkpoint
  with no trial lost or repeated (the same trials, seeds and order as an uninterrupted run).
- GCS killed (SIGKILL) mid-trial with a real-time swarm: the allies hold after ``FS_GCS_TIMEOUT``,
  then return home; a new ``cuas gcs`` on the same store finds the vehicles and carries on, and
  the killed GCS's trial record is intact up to its last tick.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from gcs.link.mavlink import MavlinkLink
from sim_vehicles.errors import LinkError
from sim_vehicles.protocol import codec
from sim_vehicles.world import AllyActions
from tests.gcs._live import SwarmProcess, play_trial
from tests.gcs.conftest import free_udp_port
from tests.gcs.test_faults_link import SHORT_SCENARIO

D = codec.dialect()


# -- the swarm killed ----------------------------------------------------------------------------


def test_swarm_killed_mid_trial_allies_lost_within_3_s_then_found_again():
    port = free_udp_port()
    link = MavlinkLink("decoy", listen=("127.0.0.1", port), quiet=True, step_timeout_s=0.1, retries=5)
    try:
        sw = SwarmProcess("decoy", port, seed=0)
        rec = play_trial(link, 7, max_ticks=30, deadline=time.monotonic() + 30.0)
        assert rec.ticks == 30 and link.allies_online() == [1, 2, 3, 4, 5]
        os.kill(sw.pid, signal.SIGKILL)
        killed = time.monotonic()
        sw.proc.wait(10)
        lost_after = None
        while time.monotonic() - killed < 5.0:
            link.pump(0.05)
            if not link.allies_online() and lost_after is None:
                lost_after = time.monotonic() - killed
                break
        assert lost_after is not None and lost_after <= 3.0 + 0.2, f"allies still online {lost_after}"
        # the GCS keeps running: a step fails with a clean LinkError after its bounded retries
        t0 = time.monotonic()
        with pytest.raises(LinkError):
            link.step(AllyActions.hold(5, 1))
        assert time.monotonic() - t0 < 5.0
        # the swarm comes back on the same GCS port: found again, and a new trial plays to its end
        sw2 = SwarmProcess("decoy", port, seed=0)
        try:
            t_back = time.monotonic()
            while link.allies_online() != [1, 2, 3, 4, 5] and time.monotonic() - t_back < 5.0:
                link.pump(0.05)
            assert link.allies_online() == [1, 2, 3, 4, 5]
            found_after = time.monotonic() - t_back
            rec2 = play_trial(link, 7, max_ticks=30, deadline=time.monotonic() + 30.0)
            assert rec2.ticks == 30
            # the same seed gives the same trial as before the kill
            assert all(np.array_equal(a, b) for a, b in zip(rec.ally_pos, rec2.ally_pos))
            assert sw2.alive()
        finally:
            sw2.stop()
        print({"allies_lost_after_s": round(lost_after, 2), "found_again_after_s": round(found_after, 2)})
    finally:
        link.close()


# -- the training killed ----------------------------------------------------------------------


def _train(out: Path, *extra: str, scenario: Path) -> subprocess.Popen:
    cmd = [
        sys.executable,
        "-m",
        "gcs",
        "train",
        "--link",
        "inproc",
        "--scenario",
        str(scenario),
        "--trials",
        "8",
        "--checkpoint-every",
        "2",
        "--learning-starts",
        "50",
        "--seed",
        "3",
        "--no-progress",
        *extra,
    ]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _rows(out: Path) -> list[dict]:
    p = out / "metrics.jsonl"
    return [json.loads(line) for line in p.read_text().splitlines()] if p.exists() else []


@pytest.mark.slow
def test_training_killed_mid_run_resumes_with_no_trial_lost_or_repeated(tmp_path):
    sc = tmp_path / "short.yaml"
    sc.write_text(SHORT_SCENARIO)
    ref_dir, run_dir = tmp_path / "ref", tmp_path / "run"
    ref = _train(ref_dir, "--out", str(ref_dir), scenario=sc)
    run = _train(run_dir, "--out", str(run_dir), scenario=sc)
    try:
        deadline = time.monotonic() + 120.0
        while time.monotonic() < deadline and run.poll() is None:
            if len(_rows(run_dir)) >= 5 and (run_dir / "last.pt").exists():
                break
            time.sleep(0.05)
        assert run.poll() is None, "training finished before it could be killed: " + run.stderr.read()[-300:]
        run.send_signal(signal.SIGKILL)
        run.wait(10)
        done_at_kill = len(_rows(run_dir))
        assert 0 < done_at_kill < 8
        res = subprocess.run(
            [sys.executable, "-m", "gcs", "train", "--resume", str(run_dir), "--no-progress", "--json"],
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert res.returncode == 0, res.stderr[-500:]
        assert ref.wait(300) == 0, ref.stderr.read()[-500:]
    finally:
        for p in (ref, run):
            if p.poll() is None:
                p.kill()
    rows, ref_rows = _rows(run_dir), _rows(ref_dir)
    assert [r["trial"] for r in rows] == list(range(1, 9)), [r["trial"] for r in rows]  # none lost, none twice
    assert [r["seed"] for r in rows] == [r["seed"] for r in ref_rows]  # the same trials as without the kill
    csv = (run_dir / "metrics.csv").read_text().splitlines()
    assert len(csv) == 1 + 8
    print(
        {
            "trials_done_when_killed": done_at_kill,
            "trials_after_resume": len(rows),
            "same_outcomes_as_uninterrupted": sum(a["outcome"] == b["outcome"] for a, b in zip(rows, ref_rows)),
        }
    )


# -- the ground station killed (needs ``cuas gcs`` and its trial store) -------------------------------


def _gcs_app_missing() -> str | None:
    try:
        import gcs.app.station  # noqa: F401
        import gcs.cli.gcs  # noqa: F401
    except ImportError as exc:
        return f"needs the ground-station application (cuas gcs, gcs.app.station): {exc}"
    return None


class Observer:
    """A plain MAVLink client that watches the allies' modes without being a GCS (no GCS heartbeat,
    so it does not hold off the failsafe): it asks each vehicle for its HEARTBEAT every 0.5 s."""

    def __init__(self, ports: list[int]) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.ports = ports
        self.fr = codec.Framer(codec.make_mav(42, 1))
        self.modes: dict[int, int] = {}
        self.params: dict[tuple[int, str], float] = {}
        self._next = 0.0

    def poll(self, timeout_s: float) -> None:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if time.monotonic() >= self._next:
                self._next = time.monotonic() + 0.5
                for i, port in enumerate(self.ports):
                    m = D.MAVLink_command_long_message(i + 1, 1, D.MAV_CMD_REQUEST_MESSAGE, 0, 0, 0, 0, 0, 0, 0, 0)
                    self.sock.sendto(self.fr.pack(m), ("127.0.0.1", port))
            try:
                data, _ = self.sock.recvfrom(65536)
            except BlockingIOError:
                time.sleep(0.01)
                continue
            for mid, s, _, m in self.fr.parse(data)[0]:
                if mid == 0 and 1 <= s <= len(self.ports):
                    self.modes[s] = m.custom_mode
                elif mid == 22:
                    pid = m.param_id.decode() if isinstance(m.param_id, bytes) else m.param_id
                    self.params[(s, pid.rstrip("\x00"))] = m.param_value

    def set_param(self, name: str, value: float) -> None:
        for i, port in enumerate(self.ports):
            m = D.MAVLink_param_set_message(i + 1, 1, name.encode(), value, D.MAV_PARAM_TYPE_REAL32)
            self.sock.sendto(self.fr.pack(m), ("127.0.0.1", port))

    def close(self) -> None:
        self.sock.close()


def _gcs(port: int, store: Path, *extra: str) -> subprocess.Popen:
    cmd = [
        sys.executable,
        "-m",
        "gcs",
        "gcs",
        "--listen",
        f"127.0.0.1:{port}",
        "--record",
        str(store),
        "--scenario",
        "decoy",
        "--tactic",
        "threat",
        "--connect-timeout",
        "20",
        *extra,
    ]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _trials(store: Path) -> list:
    """The trial store's trials (read through ``gcs.store``; [] while there is no store yet)."""
    from gcs.store import TrialStore

    try:
        with TrialStore.open(store) as ts:
            return ts.trials()
    except Exception:  # not created yet, or being created
        return []


def _store_ticks(store: Path) -> int:
    return max((t.ticks for t in _trials(store)), default=0)


def _record_check(store: Path, trial_id: int) -> dict:
    """Integrity of the SQLite file and the ticks of one trial's samples (read-only)."""
    from gcs.store import DB_NAME

    con = sqlite3.connect(f"file:{store / DB_NAME}?mode=ro", uri=True, timeout=5.0)
    try:
        ok = con.execute("PRAGMA integrity_check").fetchone()[0]
        ticks = [
            r[0] for r in con.execute("SELECT DISTINCT tick FROM samples WHERE trial_id = ? ORDER BY tick", (trial_id,))
        ]
    finally:
        con.close()
    return {"integrity": ok, "sample_ticks": ticks}


@pytest.mark.slow
@pytest.mark.skipif(_gcs_app_missing() is not None, reason=str(_gcs_app_missing()))
def test_gcs_killed_mid_trial_allies_hold_then_return_new_gcs_carries_on(tmp_path):
    port = free_udp_port()
    store = tmp_path / "runs"
    with SwarmProcess("decoy", port, seed=0, lockstep=False, speedup=5.0) as sw:
        obs = Observer(sw.ready["allies"])
        try:
            g1 = _gcs(port, store, "--quiet")
            try:
                deadline = time.monotonic() + 60.0
                while _store_ticks(store) < 20 and time.monotonic() < deadline and g1.poll() is None:
                    time.sleep(0.2)
                assert g1.poll() is None, g1.stderr.read()[-500:]
                assert _store_ticks(store) >= 20, "the GCS recorded no ticks"
                # shorter failsafe times, set once the GCS's trial runs (a trial reset restores the
                # parameters' defaults), and read back from the PARAM_VALUE replies
                obs.set_param("FS_GCS_TIMEOUT", 1.5)
                obs.set_param("FS_GCS_HOLD", 1.5)
                obs.poll(1.0)
                n = len(sw.ready["allies"])
                assert all(obs.params.get((s, "FS_GCS_TIMEOUT")) == 1.5 for s in range(1, n + 1)), obs.params
                assert set(obs.modes.values()) == {codec.MODE_GUIDED}, obs.modes
                g1.send_signal(signal.SIGKILL)
                killed = time.monotonic()
                g1.wait(10)
            finally:
                if g1.poll() is None:
                    g1.kill()
            last_tick = _store_ticks(store)
            # hold (BRAKE) after FS_GCS_TIMEOUT, then RTL after FS_GCS_HOLD
            seen_hold = seen_rtl = None
            while time.monotonic() - killed < 10.0 and seen_rtl is None:
                obs.poll(0.2)
                modes = set(obs.modes.values())
                if seen_hold is None and modes == {codec.MODE_BRAKE}:
                    seen_hold = time.monotonic() - killed
                if modes == {codec.MODE_RTL}:
                    seen_rtl = time.monotonic() - killed
            # the last GCS heartbeat went out up to 1 s (its period) before the kill
            assert seen_hold is not None and 1.5 - 1.1 <= seen_hold <= 1.5 + 1.0, (seen_hold, obs.modes)
            assert seen_rtl is not None and 1.0 <= seen_rtl - seen_hold <= 1.5 + 1.0, (seen_hold, seen_rtl, obs.modes)
            # the killed GCS's record: readable, intact up to its last tick
            first = _trials(store)
            assert len(first) == 1 and first[0].outcome is None and first[0].ticks == last_tick >= 20
            chk = _record_check(store, first[0].id)
            assert chk["integrity"] == "ok"
            if chk["sample_ticks"]:  # one commit per tick: no gap, nothing past the last tick
                st = chk["sample_ticks"]
                assert st == list(range(st[0], st[-1] + 1)) and st[-1] <= last_tick, st
            _report_kill = {
                "hold_after_s": round(seen_hold, 2),
                "rtl_after_s": round(seen_rtl, 2),
                "last_tick": last_tick,
            }
            # a new GCS on the same store finds the vehicles and carries on
            g2 = _gcs(port, store, "--max-ticks", "30", "--json")
            out, err = g2.communicate(timeout=120)
            assert g2.returncode == 0, err[-500:]
            # it rebuilt its tracks from the detections (its status line: "tracks N")
            import re

            tracks = [int(x) for x in re.findall(r"\btracks (\d+)", err)]
            assert tracks and max(tracks) > 0, err[-500:]
            obs.poll(1.0)
            assert codec.MODE_RTL not in set(obs.modes.values()), obs.modes  # GUIDED again with a GCS back
            after = _trials(store)
            assert len(after) == 2 and after[0] == first[0]  # the killed trial's record untouched
            assert after[1].ticks >= 1
            _report_kill["second_gcs"] = {
                "ticks": after[1].ticks,
                "outcome": after[1].outcome,
                "tracks_max": max(tracks),
            }
            print(_report_kill)
        finally:
            obs.close()


@pytest.mark.slow
@pytest.mark.skipif(_gcs_app_missing() is not None, reason=str(_gcs_app_missing()))
def test_swarm_killed_mid_trial_cuas_gcs_keeps_running_marks_allies_lost_and_takes_the_swarm_back():
    """The application-level variant of the first test, with a real-time swarm (5 ticks/s).

    ``cuas gcs`` must keep running while the swarm is gone, mark every ally lost (its
    ``lost_links`` events), and carry on when a swarm comes back on the same port. (It used to
    mark none lost: no tick came, so the station never looked; fixed in the station.)"""
    port = free_udp_port()
    sw = SwarmProcess("decoy", port, seed=0, lockstep=False, speedup=5.0)
    g = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "gcs",
            "gcs",
            "--listen",
            f"127.0.0.1:{port}",
            "--scenario",
            "decoy",
            "--no-record",
            "--quiet",
            "--json",
            "--max-ticks",
            "80",
            "--connect-timeout",
            "20",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    sw2 = None
    try:
        time.sleep(6.0)  # about 25 ticks
        assert g.poll() is None, g.stderr.read()[-500:]
        os.kill(sw.pid, signal.SIGKILL)
        sw.proc.wait(10)
        time.sleep(4.0)  # longer than the 3 s after which a vehicle counts as lost
        assert g.poll() is None, "cuas gcs stopped when the swarm died: " + g.stderr.read()[-500:]
        sw2 = SwarmProcess("decoy", port, seed=0, lockstep=False, speedup=5.0)
        out, err = g.communicate(timeout=90)
    finally:
        if g.poll() is None:
            g.kill()
        if sw2 is not None:
            sw2.stop()
        if sw.alive():
            sw.kill()
    assert g.returncode == 0, err[-800:]
    res = json.loads(out.strip().splitlines()[-1])
    assert res["ticks"] == 80
    events = res["lost_links"]
    lost = {e["drone"] for e in events if e["event"] == "lost"}
    back = {e["drone"] for e in events if e["event"] == "back"}
    assert lost == back == {1, 2, 3, 4, 5}, f"lost_links {events}: every ally must be marked lost, then back"
    print({"lost_links": events, "ticks": res["ticks"], "outcome": res["outcome"]})
