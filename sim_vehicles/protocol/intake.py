"""Bulk intake of a scanned burst (``framing.scan_burst``): the readable references of the passes
that sort its packets for filing, on both ends.

The swarm picks out the per-tick commands to each endpoint's own vehicle (``own_commands``); the
ground station groups the per-tick telemetry by message, each payload as a zero-padded row with
its tick (``sort_burst``), and finds each system's last packet (``senders``). The compiled forms
are ``sim_vehicles.protocol.kernels.intake``; ``CUAS_KERNELS=0`` runs these.
"""

from __future__ import annotations

import numpy as np

from sim_vehicles.compiled import kernel
from sim_vehicles.protocol.framing import HEADER_BYTES, gather_payloads
from sim_vehicles.protocol.records import Burst, HotMessages, OwnCommands


@kernel("sim_vehicles.protocol.kernels:own_commands")
def own_commands(burst: Burst, receiver_kind, receiver_sysid, commands: OwnCommands):
    """For each packet of ``burst`` that passed the checks, ``c + 1`` when it is the command
    ``commands.ids[c]``, came in a datagram to an endpoint of kind ``commands.kinds[c]`` (the
    datagram's receiver: ``receiver_kind[d]``, ``receiver_sysid[d]``) and targets that endpoint
    (its ``target_system`` byte, 0 where MAVLink 2 cut the payload short, is 0 or the
    receiver's sysid); else 0."""
    code = np.zeros(burst.start.shape[0], dtype=np.int64)
    for j in np.flatnonzero(burst.ok):
        d = burst.dgram[j]
        for c in range(commands.ids.shape[0]):
            if burst.msgid[j] == commands.ids[c] and receiver_kind[d] == commands.kinds[c]:
                at = commands.target_at[c]
                target = burst.buf[burst.start[j] + HEADER_BYTES + at] if at < burst.plen[j] else 0
                if target == 0 or target == receiver_sysid[d]:
                    code[j] = c + 1
                break
    return code


@kernel("sim_vehicles.protocol.kernels:sort_burst")
def sort_burst(burst: Burst, known, hot: HotMessages):
    """The packets of ``burst`` sorted for bulk filing: ``kind`` per packet (-1 failed a check,
    -2 from a system not ``known``, ``h`` for the message ``hot.ids[h]``, ``len(hot.ids)`` for any
    other); the hot packets' indices grouped by kind in arrival order (kind ``h`` is
    ``order[bounds[h]:bounds[h + 1]]``); their payloads as rows of ``hot.sizes[h]`` bytes,
    zero-padded, in that order (kind ``h`` from byte ``row_at[h]`` of ``rows``); and each hot
    packet's tick (``HotMessages``; 0 for the others)."""
    n_hot = hot.ids.shape[0]
    kind = np.full(burst.start.shape[0], n_hot, dtype=np.int64)
    for h in range(n_hot - 1, -1, -1):  # of two equal ids, the first
        kind[burst.msgid == hot.ids[h]] = h
    kind[~known] = -2
    kind[~burst.ok] = -1
    count = np.bincount(kind[kind >= 0], minlength=n_hot + 1)[:n_hot]
    bounds = np.concatenate(([0], np.cumsum(count))).astype(np.int64)
    row_at = np.concatenate(([0], np.cumsum(count * hot.sizes))).astype(np.int64)
    order = np.concatenate([np.flatnonzero(kind == h) for h in range(n_hot)] + [np.zeros(0, dtype=np.int64)])
    rows = np.zeros(row_at[-1], dtype=np.uint8)
    tick = np.zeros(kind.shape[0], dtype=np.int64)
    for h in range(n_hot):
        picked = order[bounds[h] : bounds[h + 1]]
        block = gather_payloads(burst.buf, burst.start[picked], burst.plen[picked], int(hot.sizes[h]))
        rows[row_at[h] : row_at[h + 1]] = block.reshape(-1)
        at = hot.tick_at[h]
        stamp = block[:, at : at + 4].copy().view("<u4")[:, 0].astype(np.int64)
        tick[picked] = np.rint(stamp / hot.tick_ms[h]).astype(np.int64) if hot.tick_ms[h] > 0 else stamp
    return kind, order.astype(np.int64), bounds, rows, row_at, tick


@kernel("sim_vehicles.protocol.kernels:senders")
def senders(sysid, use, off_clock):
    """The systems of the packets ``use`` (sysids < 256) in the order they first appear: their
    sysids, the index of each one's last packet, and of its last packet ``off_clock`` (-1 if
    none)."""
    last: dict[int, int] = {}
    last_off: dict[int, int] = {}
    for j in np.flatnonzero(use).tolist():
        s = int(sysid[j])
        last[s] = j  # a dict keeps the order of first insertion
        if off_clock[j]:
            last_off[s] = j
    systems = list(last)
    return (
        np.array(systems, dtype=np.int64),
        np.array([last[s] for s in systems], dtype=np.int64),
        np.array([last_off.get(s, -1) for s in systems], dtype=np.int64),
    )
