"""Bounded busy polling for the lockstep link, on both ends (the swarm and ``MavlinkLink``).

A lockstep tick is a ping-pong: each end waits for the other's datagrams, then works. Waking a
process that sleeps in ``select`` costs tens of microseconds, and on a virtual machine whose vCPU
has halted up to ~100 µs, twice per tick on each end. So a wait first polls without blocking for
up to ``budget_s``, and only then blocks (Linux's ``net.core.busy_poll`` does the same below the
socket layer, for devices that support it; loopback does not).

It spins only while the recent waits were short: ``BusyPoll`` keeps an exponential average of
how long its waits took, and a wait spins only while that average is below the budget. A peer
that takes its time (a slow policy, a person at the console, a paused GCS) is waited for asleep,
as before. With one CPU it never spins: the spinning process would hold the CPU its peer needs.
"""

from __future__ import annotations

import os
import time

DEFAULT_BUDGET_S = 0.002
"""Lockstep default on both ends: a 5v3 tick is ~1 ms, each end waits ~0.5 ms of it."""
AVERAGE_WEIGHT = 0.125  # of the newest wait in the average


def cpus() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


class BusyPoll:
    """``wait(poll, timeout_s)``: ``poll(0.0)`` until it returns something true or ``budget_s``
    has passed, then ``poll(the rest of timeout_s)``; returns the last result. ``budget_s`` 0 (or
    one CPU) is a plain ``poll(timeout_s)``."""

    def __init__(self, budget_s: float = DEFAULT_BUDGET_S) -> None:
        if not budget_s >= 0.0:
            raise ValueError(f"busy-poll budget must be >= 0 s, got {budget_s!r}")
        self.budget_s = float(budget_s) if cpus() >= 2 else 0.0
        self.average_s = 0.0  # of the recent waits (how long until poll returned)
        self.spins = 0  # waits that ended while spinning
        self.sleeps = 0  # waits that blocked

    def wait(self, poll, timeout_s: float):
        now = time.monotonic
        t0 = now()
        budget = self.budget_s
        if budget > 0.0 and self.average_s < budget:
            end = t0 + min(budget, timeout_s)
            while True:
                r = poll(0.0)
                if r:
                    self.spins += 1
                    break
                t = now()
                if t >= end:
                    self.sleeps += 1
                    r = poll(max(0.0, t0 + timeout_s - t))
                    break
        else:
            self.sleeps += 1
            r = poll(timeout_s)
        self.average_s += AVERAGE_WEIGHT * ((now() - t0) - self.average_s)
        return r
