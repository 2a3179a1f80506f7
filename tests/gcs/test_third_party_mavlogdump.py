"""``cuas swarm --tlog`` writes the blue link in the .tlog format that ``mavlogdump.py`` reads."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from tests.gcs.conftest import free_udp_port

MAVLOGDUMP = str(Path(sys.executable).with_name("mavlogdump.py"))


def test_mavlogdump_reads_the_swarm_tlog(tmp_path):
    tlog = tmp_path / "blue.tlog"
    port = free_udp_port()
    run = subprocess.run(
        [
            sys.executable,
            "-m",
            "gcs",
            "swarm",
            "--scenario",
            "decoy",
            "--speedup",
            "20",
            "--gcs",
            f"127.0.0.1:{port}",
            "--duration",
            "1.5",
            "--tlog",
            str(tlog),
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert run.returncode == 0, run.stderr
    assert tlog.stat().st_size > 1000
    dump = subprocess.run(
        [sys.executable, MAVLOGDUMP, "--types", "HEARTBEAT,LOCAL_POSITION_NED,GLOBAL_POSITION_INT", str(tlog)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert dump.returncode == 0, dump.stderr
    lines = dump.stdout.splitlines()
    assert sum("HEARTBEAT" in line for line in lines) >= 5
    assert sum("LOCAL_POSITION_NED" in line for line in lines) >= 5 * 20
    assert any("GLOBAL_POSITION_INT" in line for line in lines)


def test_tlog_holds_both_directions_one_packet_per_record(tmp_path):
    """Commands from the GCS come several to a datagram; the tlog still has one packet per record."""
    from gcs.link.mavlink import MavlinkLink
    from sim_vehicles.world import AllyActions
    from tests.gcs.conftest import swarm_thread

    tlog = tmp_path / "both.tlog"
    port = free_udp_port()
    with swarm_thread(scenario="decoy", gcs=("127.0.0.1", port), lockstep=True, tlog=str(tlog)):
        link = MavlinkLink("decoy", listen=("127.0.0.1", port), quiet=True)
        try:
            d = link.reset(1)
            for _ in range(10):
                d = link.step(AllyActions.hold(len(d.allies), 1))
        finally:
            link.close()
    dump = subprocess.run(
        [sys.executable, MAVLOGDUMP, "--types", "SET_POSITION_TARGET_LOCAL_NED,LOCAL_POSITION_NED", str(tlog)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert dump.returncode == 0, dump.stderr
    lines = dump.stdout.splitlines()
    assert sum("SET_POSITION_TARGET_LOCAL_NED" in line for line in lines) == 5 * 10
    assert sum(line.split(": ", 1)[1].startswith("LOCAL_POSITION_NED") for line in lines if ": " in line) >= 5 * 11
