"""Fixtures of the link tests: a swarm served from a thread of the test process, free UDP ports."""

from __future__ import annotations

import os
import random
import threading
from contextlib import contextmanager

import pytest

from gcs import faults
from sim_vehicles.swarm import Swarm, SwarmConfig

_PORTS = random.Random(os.getpid())


def free_udp_port() -> int:
    """A free loopback UDP port outside the kernel's ephemeral range (``gcs.faults.free_udp_port``)."""
    return faults.free_udp_port(_PORTS)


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
