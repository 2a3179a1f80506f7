"""MAVProxy headless (``mavproxy.py --non-interactive``): every vehicle detected, parameters
downloaded, a mode change and an arm acknowledged (read back from MAVProxy's own telemetry log)."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from pymavlink import mavutil

from tests.gcs.conftest import free_udp_port, swarm_thread

MAVPROXY = shutil.which("mavproxy.py") or str(Path(sys.executable).with_name("mavproxy.py"))


@pytest.mark.skipif(not Path(MAVPROXY).exists(), reason="MAVProxy is not installed")
def test_mavproxy_sees_every_vehicle_downloads_params_and_gets_acks(tmp_path):
    port = free_udp_port()
    with swarm_thread(scenario="decoy", seed=1, gcs=("127.0.0.1", port), lockstep=False, speedup=5.0) as sw:
        cmd = [
            sys.executable,
            MAVPROXY,
            f"--master=udpin:127.0.0.1:{port}",
            "--non-interactive",
            f"--state-basedir={tmp_path}",
            "--cmd=set param_ftp 0; param fetch; repeat add 1.5 mode RTL; repeat add 1.5 arm throttle",
        ]
        try:
            out = subprocess.run(cmd, capture_output=True, text=True, timeout=9, cwd=tmp_path).stdout
        except subprocess.TimeoutExpired as exc:
            out = exc.stdout.decode() if isinstance(exc.stdout, bytes) else (exc.stdout or "")
        modes = sw.fleet.mode.copy()
    assert sorted(int(s) for s in re.findall(r"Detected vehicle (\d+):1 on link", out)) == [1, 2, 3, 4, 5]
    assert "online system 1" in out
    assert re.search(r"Received 8 parameters", out), out
    assert "Got COMMAND_ACK: DO_SET_MODE: ACCEPTED" in out
    assert "Got COMMAND_ACK: COMPONENT_ARM_DISARM: ACCEPTED" in out
    assert modes[0] == 6  # RTL on the target system
    tlog = next(tmp_path.rglob("mav.tlog"))
    log = mavutil.mavlink_connection(str(tlog))
    acks = set()
    while (m := log.recv_match(type="COMMAND_ACK")) is not None:
        acks.add((m.command, m.result))
    assert (176, 0) in acks and (400, 0) in acks
