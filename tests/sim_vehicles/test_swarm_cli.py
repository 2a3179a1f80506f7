"""``cuas swarm`` as a command: ready line, bad input as one-line errors, logs, clean SIGTERM."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time

import pytest

from tests.gcs.conftest import free_udp_port


def cuas(*args, timeout=60):
    return subprocess.run([sys.executable, "-m", "gcs", *args], capture_output=True, text=True, timeout=timeout)


def test_swarm_runs_and_reports(tmp_path):
    port = free_udp_port()
    det = tmp_path / "det.jsonl"
    r = cuas(
        "swarm",
        "--scenario",
        "decoy",
        "--speedup",
        "20",
        "--gcs",
        f"127.0.0.1:{port}",
        "--duration",
        "1",
        "--json",
        "--detections-log",
        str(det),
    )
    assert r.returncode == 0, r.stderr
    lines = [json.loads(line) for line in r.stdout.splitlines()]
    ready, end = lines[0], lines[-1]
    assert ready["event"] == "ready" and len(ready["allies"]) == 5 and ready["scenario"] == "decoy"
    assert end["event"] == "exit" and end["ticks"] >= 5
    assert r.stderr.count("unauthenticated") == 1
    scans = [json.loads(line) for line in det.read_text().splitlines()]
    assert scans and {"t", "sensor_id", "sensor_kind", "sensor_pos", "detections"} <= set(scans[0])
    assert (tmp_path / "det.truth.jsonl").exists()


def test_bad_input_is_one_line_exit_2(tmp_path):
    short = tmp_path / "key"
    short.write_bytes(b"x" * 7)
    for args, words in (
        (("--signing-key", str(short)), "expected 32 bytes"),
        (("--signing-key", str(tmp_path / "none")), "cannot read"),
        (("--scenario", "no-such"), "no-such"),
        (("--speedup", "0"), "speedup"),
        (("--gcs", "nonsense"), "HOST:PORT"),
        (("--busy-poll-us", "-5"), "--busy-poll-us"),
        (("--busy-poll-us", "nan"), "--busy-poll-us"),
    ):
        r = cuas("swarm", "--duration", "0.2", *args)
        assert r.returncode == 2, (args, r.stderr)
        err = r.stderr.strip().splitlines()
        assert len(err) == 1 and words in err[0] and "Traceback" not in r.stderr, (args, r.stderr)


def test_signed_swarm_is_quiet_about_authentication(tmp_path):
    key = tmp_path / "key"
    key.write_bytes(bytes(range(32)))
    r = cuas(
        "swarm",
        "--scenario",
        "decoy",
        "--lockstep",
        "--duration",
        "0.3",
        "--signing-key",
        str(key),
        "--gcs",
        f"127.0.0.1:{free_udp_port()}",
    )
    assert r.returncode == 0 and "unauthenticated" not in r.stderr


def test_sigterm_stops_cleanly(tmp_path):
    tlog = tmp_path / "x.tlog"
    p = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "gcs",
            "swarm",
            "--scenario",
            "decoy",
            "--speedup",
            "10",
            "--json",
            "--gcs",
            f"127.0.0.1:{free_udp_port()}",
            "--tlog",
            str(tlog),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert json.loads(p.stdout.readline())["event"] == "ready"
        time.sleep(0.5)
        p.send_signal(signal.SIGTERM)
        out, _ = p.communicate(timeout=10)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 0
    assert json.loads(out.splitlines()[-1])["event"] == "exit"
    assert tlog.stat().st_size > 0


@pytest.mark.parametrize("rounds", [4, pytest.param(20, marks=pytest.mark.slow)])
def test_a_stop_right_after_ready_still_prints_the_exit_counters(rounds):
    """SIGINT soon after the ready line, a GCS link listening: the swarm stops cleanly, prints its
    exit counters, then exits 130 like every interrupted subcommand. It used to die now and then
    (about 1 round in 8) with a KeyboardInterrupt raised outside its serving loop: no counters.
    4 rounds by default (a swarm start each), 20 with ``-m slow``."""
    from gcs.link.mavlink import MavlinkLink
    from tests.gcs._live import SwarmProcess

    bad = []
    for k in range(rounds):
        link = MavlinkLink("default", listen=("127.0.0.1", 0), quiet=True)
        try:
            sw = SwarmProcess("default", link.address[1], seed=0)
            link.pump(0.3)
            stats = sw.stop()
            if stats.get("event") != "exit" or sw.proc.returncode != 130:
                bad.append((k, sw.proc.returncode, sw.stderr.strip()[-200:]))
        finally:
            link.close()
    assert not bad, bad
