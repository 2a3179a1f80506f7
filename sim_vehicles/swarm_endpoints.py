"""The swarm's MAVLink endpoints: one UDP socket per vehicle and for the clock, with its codec state and peers."""

from __future__ import annotations

import socket

from sim_vehicles.protocol import codec

MAX_DATAGRAM = 1400
RAW_IDS = (84, 54003, 54004, 54005)  # the per-tick commands: parsed to wire tuples, no message objects


class Endpoint:
    """One MAVLink endpoint: its socket, its pymavlink state, who it talks to."""

    __slots__ = ("sock", "mav", "fr", "sysid", "compid", "peers", "kind", "index")

    def __init__(self, host: str, port: int, sysid: int, compid: int, key: bytes | None, kind: str, index: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.sock.bind((host, port))
        self.sock.setblocking(False)
        self.mav = codec.make_mav(sysid, compid, key)
        self.fr = codec.Framer(self.mav, raw_ids=RAW_IDS)
        self.sysid = sysid
        self.compid = compid
        self.peers: dict[tuple, float] = {}
        self.kind = kind
        self.index = index
