"""``cuas bench link``: lockstep ticks per second over UDP, swarm and GCS link in two processes.

The swarm runs as ``cuas swarm --lockstep`` in a subprocess; this process drives it through a
``MavlinkLink`` with hold commands (no policy), decoding every message it receives. Figures per
scenario: ticks/s, and messages and bytes per tick in both directions (GCS side).
"""

from __future__ import annotations

import os
import subprocess
import sys
import time

from gcs.link.mavlink import MavlinkLink
from sim_vehicles.world import AllyActions

CASES = (("5v3", "decoy"), ("50v100", "overloaded"))


def start_swarm(scenario: str, gcs_port: int, *, seed: int = 0, lockstep: bool = True, speedup: float = 1.0,
                extra: tuple[str, ...] = ()) -> subprocess.Popen:
    """Start ``cuas swarm`` in a subprocess sending to 127.0.0.1:``gcs_port``."""
    cmd = [sys.executable, "-m", "gcs", "swarm", "--scenario", scenario, "--seed", str(seed),
           "--gcs", f"127.0.0.1:{gcs_port}"]
    cmd += ["--lockstep"] if lockstep else ["--speedup", str(speedup)]
    cmd += list(extra)
    return subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=os.environ.copy())


def stop(proc: subprocess.Popen) -> None:
    proc.terminate()
    try:
        proc.wait(timeout=5)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def _proc_cpu_s(pid: int) -> float:
    """User + system CPU seconds of a process (Linux /proc), NaN elsewhere."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return float("nan")


def measure(scenario: str, ticks: int, seed: int = 0) -> dict:
    link = MavlinkLink(scenario, listen=("127.0.0.1", 0), quiet=True)
    proc = start_swarm(scenario, link.address[1], seed=seed)
    try:
        data = link.reset(seed)
        n, g = len(data.allies), link.n_sensors
        hold = AllyActions.hold(n, max(g, 1))
        for _ in range(20):  # warm-up
            data = link.step(hold)
        m0, b0, s0, sb0 = link.messages_received, link.bytes_received, link.messages_sent, link.bytes_sent
        t0 = time.perf_counter()
        c0, w0 = time.process_time(), _proc_cpu_s(proc.pid)
        done = 0
        for _ in range(ticks):
            data = link.step(hold)
            if data.status.done:
                done += 1
                seed += 1
                data = link.reset(seed)
                hold = AllyActions.hold(len(data.allies), max(link.n_sensors, 1))
        dt = time.perf_counter() - t0
        c1, w1 = time.process_time(), _proc_cpu_s(proc.pid)
        return {
            "cpu_ms_per_tick_gcs": (c1 - c0) / ticks * 1e3,
            "cpu_ms_per_tick_swarm": (w1 - w0) / ticks * 1e3,
            "ticks_per_s": ticks / dt,
            "msgs_in_per_tick": (link.messages_received - m0) / ticks,
            "bytes_in_per_tick": (link.bytes_received - b0) / ticks,
            "msgs_out_per_tick": (link.messages_sent - s0) / ticks,
            "bytes_out_per_tick": (link.bytes_sent - sb0) / ticks,
            "retransmits": link.retransmits,
        }
    finally:
        stop(proc)
        link.close()


def run(quick: bool = False) -> dict:
    out: dict = {}
    for tag, scenario in CASES:
        ticks = (300 if tag == "5v3" else 60) if quick else (3000 if tag == "5v3" else 500)
        r = measure(scenario, ticks)
        out[f"link_ticks_per_s_{tag}"] = round(r["ticks_per_s"], 1)
        for k in ("cpu_ms_per_tick_gcs", "cpu_ms_per_tick_swarm", "msgs_in_per_tick", "bytes_in_per_tick", "msgs_out_per_tick", "bytes_out_per_tick"):
            out[f"link_{k}_{tag}"] = round(r[k], 3 if k.startswith("cpu") else 1)
        out[f"link_retransmits_{tag}"] = r["retransmits"]
    return out
