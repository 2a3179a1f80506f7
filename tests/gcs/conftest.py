"""Fixtures of the link tests: a swarm served from a thread of the test process, free UDP ports."""

from __future__ import annotations

import os
import random
import socket
import threading
from contextlib import contextmanager
from pathlib import Path

import pytest

from sim_vehicles.swarm import Swarm, SwarmConfig


def _outside_ephemeral_range() -> tuple[int, int]:
    """A range of ports the kernel never hands out to a socket bound to port 0."""
    try:
        lo, hi = map(int, Path("/proc/sys/net/ipv4/ip_local_port_range").read_text().split())
    except (OSError, ValueError):
        lo, hi = 32768, 60999
    return (1024, lo - 1) if lo - 1024 >= 2000 else (max(hi + 1, 1024), 65535)


_PORT_RANGE = _outside_ephemeral_range()
_PORTS = random.Random(os.getpid())


def free_udp_port() -> int:
    """A free loopback UDP port outside the kernel's ephemeral range, so that a socket bound to
    port 0 meanwhile (every swarm endpoint is one) can never take it before the test binds it."""
    for _ in range(200):
        port = _PORTS.randint(*_PORT_RANGE)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                continue
        return port
    raise RuntimeError("no free UDP port outside the ephemeral range")


@contextmanager
def swarm_thread(**kw):
    """A ``Swarm`` serving in a daemon thread (loopback, bounded: stopped and closed on exit)."""
    sw = Swarm(SwarmConfig(**kw))
    stop = threading.Event()
    th = threading.Thread(target=sw.run, kwargs={"stop": stop.is_set, "duration_s": 120.0}, daemon=True)
    th.start()
    try:
        yield sw
    finally:
        stop.set()
        th.join(5.0)
        sw.close()


@pytest.fixture
def udp_port() -> int:
    return free_udp_port()
