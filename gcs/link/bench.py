"""``cuas bench link``: lockstep ticks per second over UDP, swarm and GCS link in two processes.

The swarm runs as ``cuas swarm --lockstep`` in a subprocess; this process drives it through a
``MavlinkLink`` with hold commands (no policy), decoding every message it receives. Figures per
scenario: ticks/s, and messages and bytes per tick in both directions (GCS side).

Both ends poll their sockets for up to 2 ms before they sleep (``sim_vehicles.protocol.busypoll``): their
CPU figures then count the polling too. ``*_no_busy_poll`` is the 5v3 case with both asleep while
they wait (``cuas swarm --busy-poll-us 0``), with the CPU the link's work takes.

``link_floor_ticks_per_s_*`` is what the sockets alone allow: two processes exchange, per
lockstep tick, as many datagrams of the same mean sizes as the real link did (measured on the
GCS side), with the same ``select`` + ``recvfrom`` / ``sendto`` calls from Python and no other
work. It is the ceiling of this design on the machine: the real link's figure can only be lower.
"""

from __future__ import annotations

import multiprocessing
import os
import select
import socket
import time

from gcs.link.launch import SwarmProcess
from gcs.link.mavlink import MavlinkLink
from sim_vehicles.world import AllyActions

CASES = (("5v3", "decoy"), ("50v100", "overloaded"))


def _proc_cpu_s(pid: int) -> float:
    """User + system CPU seconds of a process (Linux /proc), NaN elsewhere."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return float("nan")


def _echo(sock: socket.socket, peer, n_in: int, n_out: int, size_out: int) -> None:
    """The floor's swarm: per tick, read ``n_in`` datagrams, answer ``n_out``; stop on b"q"."""
    payload = bytes(size_out)
    sock.setblocking(False)
    while True:
        got = 0
        while got < n_in:
            try:
                data = sock.recv(65536)
            except BlockingIOError:
                select.select([sock], [], [], 1.0)
                continue
            if data == b"q":
                return
            got += 1
        for _ in range(n_out):
            sock.sendto(payload, peer)


def floor(n_up: int, n_down: int, size_up: int, size_down: int, ticks: int) -> float:
    """Lockstep ticks per second of bare UDP: ``n_up`` datagrams of ``size_up`` bytes to the other
    process, ``n_down`` of ``size_down`` back, per tick (loopback, two processes)."""
    n_up, n_down = max(1, n_up), max(1, n_down)
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    far = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", 0))
    far.bind(("127.0.0.1", 0))
    for sk in (gcs, far):
        sk.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
    ctx = multiprocessing.get_context("fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn")
    proc = ctx.Process(target=_echo, args=(far, gcs.getsockname(), n_up, n_down, size_down), daemon=True)
    proc.start()
    far_addr = far.getsockname()
    payload = bytes(size_up)
    gcs.setblocking(False)

    def tick() -> None:
        for _ in range(n_up):
            gcs.sendto(payload, far_addr)
        got = 0
        while got < n_down:
            try:
                gcs.recv(65536)
                got += 1
            except BlockingIOError:
                if not select.select([gcs], [], [], 5.0)[0]:
                    raise TimeoutError("link floor: the echo process stopped answering") from None

    try:
        for _ in range(min(200, ticks)):
            tick()
        t0 = time.perf_counter()
        for _ in range(ticks):
            tick()
        return ticks / (time.perf_counter() - t0)
    finally:
        gcs.sendto(b"q", far_addr)
        proc.join(timeout=5)
        if proc.is_alive():
            proc.kill()
        gcs.close()
        far.close()


def measure(scenario: str, ticks: int, seed: int = 0, busy_poll_s: float | None = None) -> dict:
    """The link driven for ``ticks`` lockstep ticks; ``busy_poll_s`` sets both ends' busy-poll
    budget (None: their default)."""
    bp = {} if busy_poll_s is None else {"busy_poll_s": busy_poll_s}
    link = MavlinkLink(scenario, listen=("127.0.0.1", 0), quiet=True, **bp)
    extra = () if busy_poll_s is None else ("--busy-poll-us", f"{busy_poll_s * 1e6:g}")
    swarm = SwarmProcess(scenario, seed, link.address[1], extra=extra)
    try:
        data = link.reset(seed)
        n, g = len(data.allies), link.n_sensors
        hold = AllyActions.hold(n, max(g, 1))
        for _ in range(20):  # warm-up
            data = link.step(hold)
        m0, b0, s0, sb0 = link.messages_received, link.bytes_received, link.messages_sent, link.bytes_sent
        d0, ds0 = link.datagrams_received, link.datagrams_sent
        t0 = time.perf_counter()
        c0, w0 = time.process_time(), _proc_cpu_s(swarm.proc.pid)
        done = 0
        for _ in range(ticks):
            data = link.step(hold)
            if data.status.done:
                done += 1
                seed += 1
                data = link.reset(seed)
                hold = AllyActions.hold(len(data.allies), max(link.n_sensors, 1))
        dt = time.perf_counter() - t0
        c1, w1 = time.process_time(), _proc_cpu_s(swarm.proc.pid)
        return {
            "cpu_ms_per_tick_gcs": (c1 - c0) / ticks * 1e3,
            "cpu_ms_per_tick_swarm": (w1 - w0) / ticks * 1e3,
            "ticks_per_s": ticks / dt,
            "msgs_in_per_tick": (link.messages_received - m0) / ticks,
            "bytes_in_per_tick": (link.bytes_received - b0) / ticks,
            "msgs_out_per_tick": (link.messages_sent - s0) / ticks,
            "bytes_out_per_tick": (link.bytes_sent - sb0) / ticks,
            "datagrams_in_per_tick": (link.datagrams_received - d0) / ticks,
            "datagrams_out_per_tick": (link.datagrams_sent - ds0) / ticks,
            "retransmits": link.retransmits,
        }
    finally:
        swarm.close()
        link.close()


def run(quick: bool = False) -> dict:
    out: dict = {}
    for tag, scenario in CASES:
        ticks = (300 if tag == "5v3" else 60) if quick else (3000 if tag == "5v3" else 500)
        r = measure(scenario, ticks)
        out[f"link_ticks_per_s_{tag}"] = round(r["ticks_per_s"], 1)
        for k in (
            "cpu_ms_per_tick_gcs",
            "cpu_ms_per_tick_swarm",
            "msgs_in_per_tick",
            "bytes_in_per_tick",
            "msgs_out_per_tick",
            "bytes_out_per_tick",
            "datagrams_in_per_tick",
            "datagrams_out_per_tick",
        ):
            out[f"link_{k}_{tag}"] = round(r[k], 3 if k.startswith("cpu") else 1)
        out[f"link_retransmits_{tag}"] = r["retransmits"]
        up, down = round(r["datagrams_out_per_tick"]), round(r["datagrams_in_per_tick"])
        out[f"link_floor_ticks_per_s_{tag}"] = round(
            floor(
                up, down, int(r["bytes_out_per_tick"] / max(up, 1)), int(r["bytes_in_per_tick"] / max(down, 1)), ticks
            ),
            1,
        )
        if tag == "5v3":  # both ends asleep while they wait (``--busy-poll-us 0``): the CPU they use
            r = measure(scenario, ticks, busy_poll_s=0.0)
            out[f"link_ticks_per_s_{tag}_no_busy_poll"] = round(r["ticks_per_s"], 1)
            for k in ("cpu_ms_per_tick_gcs", "cpu_ms_per_tick_swarm"):
                out[f"link_{k}_{tag}_no_busy_poll"] = round(r[k], 3)
    return out
