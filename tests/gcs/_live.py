"""Helpers of the live tests: ``cuas swarm`` as a real subprocess, a trial recorder, and a quiet
station flown by an operator script (``scripted_station``, the live-training tests').

``SwarmProcess`` starts ``python -m gcs swarm --lockstep --json`` (loopback, bounded: stopped on
exit), reads its ``ready`` line (the endpoints' ports), and stops it with SIGINT so that it prints
its ``exit`` line (the counters of ignored input).
"""

from __future__ import annotations

import io
import json
import os
import select
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from gcs import console as C
from gcs.app.station import Station, StationConfig
from policies.evaluate import load_drone_policy
from policies.rollout import Observer, run_episode
from policies.script_source import ScriptSource
from policies.stack import DecisionStack


class SwarmProcess:
    def __init__(
        self,
        scenario: str,
        gcs_port: int,
        *,
        seed: int = 0,
        lockstep: bool = True,
        speedup: float = 1.0,
        extra: tuple[str, ...] = (),
        ready_timeout_s: float = 30.0,
    ) -> None:
        cmd = [
            sys.executable,
            "-m",
            "gcs",
            "swarm",
            "--scenario",
            scenario,
            "--seed",
            str(seed),
            "--gcs",
            f"127.0.0.1:{gcs_port}",
            "--json",
        ]
        cmd += ["--lockstep"] if lockstep else ["--speedup", str(speedup)]
        cmd += list(extra)
        self.proc = subprocess.Popen(
            cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=os.environ.copy()
        )
        self.ready = self._line(ready_timeout_s)
        self.exit: dict | None = None
        self.stderr = ""

    def _line(self, timeout_s: float) -> dict:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            r, _, _ = select.select([self.proc.stdout], [], [], 0.2)
            if r:
                line = self.proc.stdout.readline()
                if not line:
                    break
                obj = json.loads(line)
                if obj.get("event") == "ready":
                    return obj
            if self.proc.poll() is not None:
                break
        err = self.proc.stderr.read() if self.proc.poll() is not None else ""
        self.kill()
        raise RuntimeError(f"cuas swarm did not start: {err.strip()[-500:]}")

    @property
    def pid(self) -> int:
        return self.proc.pid

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self) -> dict:
        """SIGINT, then the exit line's counters (``{}`` if it had died)."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
        try:
            out, err = self.proc.communicate(timeout=15)
        except subprocess.TimeoutExpired:
            self.kill()
            out, err = self.proc.communicate()
        self.stderr = err
        for line in out.splitlines():
            try:
                obj = json.loads(line)
            except ValueError:
                continue
            if obj.get("event") == "exit":
                self.exit = obj
        return self.exit or {}

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(10)

    def __enter__(self) -> SwarmProcess:
        return self

    def __exit__(self, *exc) -> None:
        if self.proc.poll() is None:
            self.stop()


@dataclass
class Record:
    """One trial as the GCS saw it, tick by tick."""

    outcome: str = ""
    ticks: int = 0
    ally_pos: list = field(default_factory=list)  # per tick, (N, 2)
    det_counts: list = field(default_factory=list)  # per tick, detections seen
    link_down_ticks: int = 0

    def same_trajectory(self, other: Record) -> bool:
        return (
            self.outcome == other.outcome
            and self.ticks == other.ticks
            and len(self.ally_pos) == len(other.ally_pos)
            and all(np.array_equal(a, b) for a, b in zip(self.ally_pos, other.ally_pos))
            and self.det_counts == other.det_counts
        )


def play_trial(
    link,
    seed: int,
    *,
    tactic: str = "threat",
    policy: str = "heuristic",
    max_ticks: int | None = None,
    deadline: float | None = None,
    on_tick=None,
) -> Record:
    """One trial of ``link``'s scenario with the GCS-side stack of ``policies.evaluate``."""
    sc = link.scenario
    ai, obs_velocity = load_drone_policy(policy, sc)
    observer = Observer("tracks", link, sc)
    stack = DecisionStack(sc.params, ai, tactic=tactic, obs_velocity=obs_velocity)
    rec = Record()

    class _Stop(Exception):
        pass

    def tick_cb(tick, tracks, decision):
        rec.ally_pos.append(tick.allies.pos_m.copy())
        rec.det_counts.append(int(sum(len(s.pos_m) for s in tick.scans)))
        rec.link_down_ticks += bool((tick.allies.functional & ~tick.allies.link_up).any())
        if on_tick is not None:
            on_tick(tick)
        if deadline is not None and time.monotonic() > deadline:
            raise TimeoutError(f"trial {seed} over its wall-time budget at tick {tick.status.tick}")
        if max_ticks is not None and len(rec.ally_pos) >= max_ticks:
            raise _Stop

    try:
        r = run_episode(link, stack, observer, seed, on_tick=tick_cb)
        rec.outcome, rec.ticks = r.outcome, r.ticks
    except _Stop:
        rec.outcome, rec.ticks = "stopped", len(rec.ally_pos)
    return rec


def udp_binds(pid: int) -> list[tuple[str, int]]:
    """The UDP (IPv4 and IPv6) addresses process ``pid`` has bound, from /proc (no psutil)."""
    inodes = set()
    fd_dir = f"/proc/{pid}/fd"
    for fd in os.listdir(fd_dir):
        try:
            target = os.readlink(os.path.join(fd_dir, fd))
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    out = []
    for table, v6 in ((f"/proc/{pid}/net/udp", False), (f"/proc/{pid}/net/udp6", True)):
        try:
            with open(table) as f:
                rows = f.read().splitlines()[1:]
        except OSError:
            continue
        for row in rows:
            cols = row.split()
            if len(cols) < 10 or cols[9] not in inodes:
                continue
            hexaddr, hexport = cols[1].split(":")
            out.append((_addr(hexaddr, v6), int(hexport, 16)))
    return out


def _addr(h: str, v6: bool) -> str:
    import ipaddress

    raw = bytes.fromhex(h)
    if not v6:
        return str(ipaddress.IPv4Address(raw[::-1]))
    # /proc prints IPv6 as four host-order 32-bit words
    words = b"".join(raw[i : i + 4][::-1] for i in range(0, 16, 4))
    return str(ipaddress.IPv6Address(words))


def scripted_station(link, crew, script: str, *, record: str | None, max_ticks: int, **learners):
    """A quiet ``Station`` on ``link`` flown by ``crew``, the operator script ``script`` (its text)
    its only source, its output in a ``StringIO``; ``learners``: its ``learning=`` or ``tactics=``."""
    config = StationConfig(record=record, tlog=False, plot=False, status=False, max_ticks=max_ticks)
    out = io.StringIO()
    sources = C.Sources([ScriptSource(script, "t.cuas")])
    return Station(link, crew, config, sources=sources, out=out, status_out=out, **learners)
