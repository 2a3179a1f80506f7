"""Fixtures of the link tests: a swarm served from a thread of the test process, free UDP ports."""

from __future__ import annotations

import socket
import threading
from contextlib import contextmanager

import pytest

from sim_vehicles.swarm import Swarm, SwarmConfig


def free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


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
