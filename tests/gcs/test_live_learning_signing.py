"""With signing on, nothing an unauthenticated sender puts on the link reaches the live learner.

A station learning live (``gcs.app.learning``) over a signed lockstep MAVLink link plays a trial
while a second process, without the key, floods the GCS's port with unsigned and wrongly signed
telemetry: every ally's position and velocity spoofed next to its target, and heartbeats. The learner's buffers B_H and B_A and its counters
are then the very same, row for row, as those of a clean run of the same seed: the link's signature
check drops and counts the forgeries (``signing_rejected``) before they become a tick, so none
becomes a sample. (On loopback the forgeries also come from other ports than the vehicles', which
the link would not take either; operator advice itself never travels on the link: it comes from
the station's own console or script.)
"""

from __future__ import annotations

import io
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from gcs import console as C
from gcs.app.learning import LiveLearning, learn_config
from gcs.app.station import Crew, Station, StationConfig
from gcs.link.mavlink import MavlinkLink
from policies.script_source import ScriptSource
from tests.gcs._live import SwarmProcess

KEY = bytes(range(40, 72))
SEED = 11
TICKS = 120

ATTACKER = r"""
import json, sys, time, socket
from sim_vehicles.protocol import codec
cfg = json.loads(sys.argv[1])
d = codec.dialect()
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
senders = [codec.Framer(codec.make_mav(i, 1)) for i in range(1, 7)]
wrong = [codec.Framer(codec.make_mav(i, 1, bytes(range(32)))) for i in range(1, 7)]
sent = 0
print("attacking", flush=True)
end = time.monotonic() + cfg["duration_s"]
while time.monotonic() < end:
    for fr in senders + wrong:
        data = fr.pack(d.MAVLink_local_position_ned_message(0, 3000.0, 2900.0, -50, 9.0, 0, 0))
        data += fr.pack(d.MAVLink_heartbeat_message(d.MAV_TYPE_QUADROTOR, d.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 4, 3))
        s.sendto(data, ("127.0.0.1", cfg["gcs"]))
        sent += 2
    time.sleep(0.002)
print(json.dumps({"sent": sent}), flush=True)
"""


def buffers(learning: LiveLearning) -> dict[str, np.ndarray]:
    run = learning.run
    return {
        f"{name}.{k}": getattr(buf, k)[: len(buf)].copy()
        for name, buf in (("b_h", run.b_h), ("b_a", run.b_a))
        for k in buf.FIELDS
    } | {"counters": np.array([run.ticks_total, run.learner.updates, len(run.b_h), len(run.b_a)])}


def live_trial(tmp_path: Path, key_file: Path, name: str, attack: bool) -> tuple[dict, dict]:
    link = MavlinkLink("default", listen=("127.0.0.1", 0), signing_key=KEY, quiet=True)
    sw = SwarmProcess("default", link.address[1], seed=SEED, extra=("--signing-key", str(key_file)))
    attacker = None
    try:
        sc = link.scenario
        cfg = learn_config(None, {"learning_starts": 0, "phi_h": 0.5}, scenario="default", tactic="closest")
        learning = LiveLearning(cfg, tmp_path / name, scenario=sc)
        crew = Crew(link, sc, tactic="closest", learned=learning.policy, expert=learning.expert)
        out = io.StringIO()
        station = Station(
            link,
            crew,
            StationConfig(record=None, status=False, max_ticks=TICKS),
            sources=C.Sources([ScriptSource("@1 intercept all 1500\n   reward all approach\n", "t.cuas")]),
            out=out,
            status_out=out,
            learning=learning,
        )
        sent = {}
        if attack:
            cfg_a = {"gcs": link.address[1], "duration_s": 120.0}
            attacker = subprocess.Popen(
                [sys.executable, "-c", ATTACKER, json.dumps(cfg_a)], stdout=subprocess.PIPE, text=True
            )
            assert attacker.stdout.readline().strip() == "attacking"
            time.sleep(0.2)
        res = station.run_trial(SEED)
        assert res.ticks == TICKS and res.outcome == "stopped"
        stats = link.stats()
        if attacker is not None:
            attacker.terminate()
            attacker.wait(timeout=10)
        station.close()
        return buffers(learning), {**sent, **stats}
    finally:
        if attacker is not None and attacker.poll() is None:
            attacker.kill()
        sw.stop()
        link.close()


def test_unsigned_senders_on_the_link_never_reach_the_learner(tmp_path):
    key_file = tmp_path / "link.key"
    key_file.write_bytes(KEY)
    clean, _ = live_trial(tmp_path, key_file, "clean", attack=False)
    attacked, stats = live_trial(tmp_path, key_file, "attacked", attack=True)
    assert stats["signing_rejected"] > 1000, stats  # the forgeries came, and were dropped
    assert clean["counters"][2] > 0 and clean["counters"][3] > 0  # operator/expert rows and the AI's
    for k in clean:
        np.testing.assert_array_equal(attacked[k], clean[k], err_msg=k)
