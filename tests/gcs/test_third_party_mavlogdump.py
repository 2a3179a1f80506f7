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
    run = subprocess.run([sys.executable, "-m", "gcs", "swarm", "--scenario", "decoy", "--speedup", "20",
                          "--gcs", f"127.0.0.1:{port}", "--duration", "1.5", "--tlog", str(tlog)],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    assert tlog.stat().st_size > 1000
    dump = subprocess.run([sys.executable, MAVLOGDUMP, "--types", "HEARTBEAT,LOCAL_POSITION_NED,GLOBAL_POSITION_INT",
                           str(tlog)], capture_output=True, text=True, timeout=60)
    assert dump.returncode == 0, dump.stderr
    lines = dump.stdout.splitlines()
    assert sum("HEARTBEAT" in line for line in lines) >= 5
    assert sum("LOCAL_POSITION_NED" in line for line in lines) >= 5 * 20
    assert any("GLOBAL_POSITION_INT" in line for line in lines)
