"""Telemetry logs (``.tlog``), the format MAVProxy and QGroundControl write and
``mavlogdump.py`` reads: each MAVLink packet preceded by its Unix time in microseconds, a
big-endian uint64. The swarm and the ground station write theirs with ``TlogWriter``.
"""

from __future__ import annotations

import struct
import time
from pathlib import Path


def split_packets(data: bytes) -> list[bytes]:
    """The MAVLink packets of one datagram (v1 and v2 framing); an unframed rest stays whole."""
    out = []
    o, n = 0, len(data)
    while o < n:
        magic = data[o]
        if magic == 0xFD and o + 3 <= n:
            size = 12 + data[o + 1] + (13 if data[o + 2] & 1 else 0)
        elif magic == 0xFE and o + 2 <= n:
            size = 8 + data[o + 1]
        else:
            out.append(data[o:])
            break
        out.append(data[o : o + size])
        o += size
    return out


class TlogWriter:
    """A ``.tlog``: each packet preceded by its Unix time as a big-endian uint64 of microseconds."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.f = open(self.path, "wb", buffering=1 << 16)
        self.packets = 0

    def write(self, data: bytes) -> None:
        stamp = struct.pack(">Q", int(time.time() * 1e6))
        for p in split_packets(data):
            self.f.write(stamp)
            self.f.write(p)
            self.packets += 1

    def flush(self) -> None:
        self.f.flush()

    def close(self) -> None:
        try:
            self.f.close()
        except OSError:
            pass
