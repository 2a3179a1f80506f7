"""The blue link's tlog and the loop's latency probe: a tap on the station's link sockets.

The station taps its own link sockets (``TlogTap``, put in place by ``Link.tap``) and writes every
packet it receives and sends, one file per recorded trial, in the ``.tlog`` format of the MAVLink
tools (big-endian uint64 microseconds before each packet). The tap also timestamps the arrival
of each tick's last datagram and the sending of its last setpoint: the loop latency of ``cuas
bench gcs``.
"""

from __future__ import annotations

import socket
import time

from sim_vehicles.protocol.tlog import TlogWriter
from sim_vehicles.ticks import Link

SETPOINT_MSGID = 84  # SET_POSITION_TARGET_LOCAL_NED


class TlogTap:
    """A socket stand-in for the link: forwards every call, logs the traffic, times the tick.

    ``last_recv_s``: ``perf_counter`` of the last datagram read; ``last_setpoint_s``: of the
    last datagram sent that starts with a SET_POSITION_TARGET_LOCAL_NED.
    """

    def __init__(self, sock: socket.socket) -> None:
        self._sock = sock
        self.tlog: TlogWriter | None = None
        self.last_recv_s = 0.0
        self.last_setpoint_s = 0.0
        self.last_recv_cpu_s = 0.0  # the same instants in this thread's CPU time
        self.last_setpoint_cpu_s = 0.0

    def recvfrom(self, n: int):
        data, addr = self._sock.recvfrom(n)
        self.last_recv_s = time.perf_counter()
        self.last_recv_cpu_s = time.thread_time()
        if self.tlog is not None:
            self.tlog.write(data)
        return data, addr

    def sendto(self, data: bytes, addr) -> int:
        r = self._sock.sendto(data, addr)
        if len(data) > 9 and data[0] == 0xFD and data[7] == SETPOINT_MSGID and data[8] == 0 and data[9] == 0:
            self.last_setpoint_s = time.perf_counter()
            self.last_setpoint_cpu_s = time.thread_time()
        if self.tlog is not None:
            self.tlog.write(data)
        return r

    def __getattr__(self, name: str):
        return getattr(self._sock, name)


def tap_link(link: Link) -> list[TlogTap]:
    """Put ``TlogTap``s on the link's sockets (its data socket first; ``Link.tap``); [] for a link without."""
    return link.tap(TlogTap)


def close_tlog(taps: list[TlogTap]) -> None:
    """Stop the taps' tlog (one writer for a trial's sockets) and close its file."""
    w = None
    for t in taps:
        w = w or t.tlog
        t.tlog = None
    if w is not None:
        w.close()
