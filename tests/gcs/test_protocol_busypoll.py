"""sim_vehicles.protocol.busypoll: spin, then sleep; only while the recent waits were short; never with one CPU."""

from __future__ import annotations

import select
import socket
import threading
import time

import pytest

from sim_vehicles.protocol import busypoll
from sim_vehicles.protocol.busypoll import BusyPoll


class Poll:
    """A poll that becomes ready at its ``ready_after``-th call, recording the timeouts asked."""

    def __init__(self, ready_after: int) -> None:
        self.ready_after = ready_after
        self.timeouts: list[float] = []

    def __call__(self, timeout: float):
        self.timeouts.append(timeout)
        return ["ready"] if len(self.timeouts) >= self.ready_after else []


@pytest.fixture(autouse=True)
def two_cpus(monkeypatch):
    monkeypatch.setattr(busypoll, "cpus", lambda: 2)


def test_spins_without_blocking_until_ready():
    bp = BusyPoll(0.5)
    p = Poll(ready_after=50)
    assert bp.wait(p, 1.0) == ["ready"]
    assert p.timeouts == [0.0] * 50
    assert (bp.spins, bp.sleeps) == (1, 0)
    assert 0.0 < bp.average_s < 0.5


def test_after_the_budget_it_blocks_for_the_rest_of_the_timeout():
    bp = BusyPoll(0.002)
    p = Poll(ready_after=10**9)
    t0 = time.monotonic()
    assert bp.wait(p, 0.05) == []
    assert time.monotonic() - t0 >= 0.002
    assert all(t == 0.0 for t in p.timeouts[:-1]) and 0.0 < p.timeouts[-1] <= 0.05 - 0.002 + 1e-3
    assert (bp.spins, bp.sleeps) == (0, 1)


def test_long_recent_waits_turn_spinning_off_short_ones_back_on():
    bp = BusyPoll(0.001)
    bp.average_s = 0.01  # the peer has been slow
    p = Poll(ready_after=1)
    bp.wait(p, 0.2)
    assert p.timeouts == [0.2]  # one blocking poll, no spinning
    for _ in range(60):  # quick answers pull the average under the budget
        bp.wait(Poll(ready_after=1), 0.2)
    assert bp.average_s < 0.001
    p = Poll(ready_after=3)
    bp.wait(p, 0.2)
    assert p.timeouts == [0.0, 0.0, 0.0]


def test_off_with_a_zero_budget_or_one_cpu(monkeypatch):
    p = Poll(ready_after=1)
    BusyPoll(0.0).wait(p, 0.3)
    assert p.timeouts == [0.3]
    monkeypatch.setattr(busypoll, "cpus", lambda: 1)
    assert BusyPoll(0.002).budget_s == 0.0


@pytest.mark.parametrize("bad", [-1e-6, float("nan")])
def test_a_bad_budget_is_an_error(bad):
    with pytest.raises(ValueError, match="busy-poll budget"):
        BusyPoll(bad)


@pytest.mark.integration
def test_a_datagram_sent_during_the_spin_is_seen():
    rx, tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM), socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    try:
        bp = BusyPoll(0.5)
        timer = threading.Timer(0.01, lambda: tx.sendto(b"x", rx.getsockname()))
        timer.start()
        r = bp.wait(lambda t: select.select([rx], [], [], t)[0], 2.0)
        timer.join()
        assert r == [rx] and rx.recv(10) == b"x" and bp.spins == 1
    finally:
        rx.close()
        tx.close()


@pytest.mark.integration
def test_both_ends_poll_in_lockstep_only():
    from gcs.link.mavlink import MavlinkLink
    from sim_vehicles.swarm import Swarm, SwarmConfig

    for lockstep in (True, False):
        s = Swarm(
            SwarmConfig(
                scenario="decoy", seed=0, gcs=("127.0.0.1", 9), lockstep=lockstep, quiet=True, busy_poll_s=0.001
            )
        )
        link = MavlinkLink("decoy", listen=("127.0.0.1", 0), quiet=True, realtime=not lockstep, busy_poll_s=0.001)
        try:
            want = 0.001 if lockstep else 0.0
            assert s._busy.budget_s == s._busy_burst.budget_s == want
            assert link._busy.budget_s == link._busy_burst.budget_s == want
        finally:
            s.close()
            link.close()
