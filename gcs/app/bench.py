"""``cuas bench gcs``: the ground station's loop over the real link, against a ``cuas swarm`` subprocess.

- ``gcs_loop_ms_p99_50v100``: scenario ``overloaded`` (50 allies, 100 enemies), the swarm in real
  time; per tick, from the arrival of the tick's last datagram (its last detections and the
  clock's status) to the sending of its last setpoint: tracker, supervision, tactics, drone
  layer, trial store, ADSB mirror and setpoints, as ``cuas gcs`` runs them (``closest`` tactic,
  heuristic drone layer, recording on). Also p50 and max, and the same p99 with the ``threat``
  tactic (an optimal assignment over 50 x 100). ``..._cpu_ms_...``: the same span in the GCS
  thread's CPU time, which a machine shared with other work does not inflate.
- ``gcs_ticks_per_s_lockstep_5v3``: scenario ``decoy`` (5 vs 3), the swarm in lockstep, the whole
  trial as ``cuas run`` plays it (recording on).
"""

from __future__ import annotations

import socket
import tempfile
import time

import numpy as np

from gcs.app.station import Crew, Station, StationConfig
from gcs.link.launch import SwarmProcess, wait_for_swarm
from gcs.link.mavlink import MavlinkLink
from sim_vehicles.scenario import load_scenario


def _session(scenario_name: str, *, speedup: float | None, tactic: str, max_ticks: int | None, seed: int = 0):

    scenario = load_scenario(scenario_name)
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # an ADSB client that never reads
    sink.bind(("127.0.0.1", 0))
    with tempfile.TemporaryDirectory(prefix="cuas-bench-gcs-") as tmp:
        link = MavlinkLink(scenario, listen=("127.0.0.1", 0), quiet=True, connect_timeout_s=60.0)
        swarm = SwarmProcess(scenario_name, seed, link.address[1], speedup=speedup, key_file=None)
        try:
            cfg = StationConfig(record=tmp, plot=False, status=False, max_ticks=max_ticks, mirror=(sink.getsockname(),))
            station = Station(link, Crew(link, scenario, tactic=tactic), cfg)
            wait_for_swarm(link, swarm, 60.0)
            t0 = time.perf_counter()
            res = station.run_trial(seed)
            wall = time.perf_counter() - t0
            station.close()
        finally:
            swarm.close()
            link.close()
            sink.close()
    return res, wall


def run(quick: bool = False) -> dict:
    out: dict = {}
    ticks = 20 if quick else 90
    warm = 5
    for tactic in ("closest", "threat"):
        res, _ = _session("overloaded", speedup=2.0, tactic=tactic, max_ticks=ticks + warm)
        ms = np.asarray(res.loop_ms[warm:], dtype=float)
        cpu = np.asarray(res.loop_cpu_ms[warm:], dtype=float)
        key = "" if tactic == "closest" else "_threat"
        out[f"gcs_loop_ms_p99_50v100{key}"] = float(np.percentile(ms, 99)) if ms.size else float("nan")
        out[f"gcs_loop_cpu_ms_p99_50v100{key}"] = float(np.percentile(cpu, 99)) if cpu.size else float("nan")
        if tactic == "closest":
            out["gcs_loop_ms_p50_50v100"] = float(np.percentile(ms, 50)) if ms.size else float("nan")
            out["gcs_loop_ms_max_50v100"] = float(ms.max()) if ms.size else float("nan")
            out["gcs_loop_cpu_ms_p50_50v100"] = float(np.percentile(cpu, 50)) if cpu.size else float("nan")
            out["gcs_loop_ticks_measured_50v100"] = int(ms.size)
        if quick:
            break
    res, wall = _session("decoy", speedup=None, tactic="closest", max_ticks=None)
    out["gcs_ticks_per_s_lockstep_5v3"] = float(res.ticks / wall) if wall > 0 else float("nan")
    out["gcs_lockstep_5v3_trial_ticks"] = int(res.ticks)
    out["gcs_loop_target_ms"] = 20.0
    return out
