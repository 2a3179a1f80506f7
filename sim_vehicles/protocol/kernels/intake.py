"""Compiled bulk intake of a scanned burst (numba): ``sim_vehicles.protocol.intake``'s passes."""

from __future__ import annotations

import numpy as np
from numba import njit

from sim_vehicles.protocol.records import Burst, HotMessages, OwnCommands

_jit = njit(cache=True, error_model="numpy")


@_jit
def own_commands(burst, receiver_kind, receiver_sysid, commands):
    """Per packet ``c + 1`` for the command ``commands.ids[c]`` to its datagram's receiver, else 0."""
    buf, start, plen, msgid, ok, dgram = burst.buf, burst.start, burst.plen, burst.msgid, burst.ok, burst.dgram
    ids, kinds, target_at = commands.ids, commands.kinds, commands.target_at
    code = np.zeros(start.shape[0], dtype=np.int64)
    for j in range(start.shape[0]):
        if not ok[j]:
            continue
        d = dgram[j]
        for c in range(ids.shape[0]):
            if msgid[j] == ids[c] and receiver_kind[d] == kinds[c]:
                t = buf[start[j] + 10 + target_at[c]] if target_at[c] < plen[j] else 0
                if t == 0 or t == receiver_sysid[d]:
                    code[j] = c + 1
                break
    return code


@_jit
def sort_burst(burst, known, hot):
    """The packets of ``burst`` sorted for bulk filing: ``kind, order, bounds, rows, row_at, tick``."""
    buf, start, plen, msgid, ok = burst.buf, burst.start, burst.plen, burst.msgid, burst.ok
    hot_ids, hot_sizes, tick_at, tick_ms = hot.ids, hot.sizes, hot.tick_at, hot.tick_ms
    n = start.shape[0]
    n_hot = hot_ids.shape[0]
    kind = np.empty(n, dtype=np.int64)
    count = np.zeros(n_hot + 1, dtype=np.int64)
    for j in range(n):
        if not ok[j]:
            kind[j] = -1
        elif not known[j]:
            kind[j] = -2
        else:
            k = n_hot
            for h in range(n_hot):
                if msgid[j] == hot_ids[h]:
                    k = h
                    break
            kind[j] = k
            count[k] += 1
    bounds = np.zeros(n_hot + 1, dtype=np.int64)
    row_at = np.zeros(n_hot + 1, dtype=np.int64)
    for h in range(n_hot):
        bounds[h + 1] = bounds[h] + count[h]
        row_at[h + 1] = row_at[h] + count[h] * hot_sizes[h]
    order = np.empty(bounds[n_hot], dtype=np.int64)
    rows = np.zeros(row_at[n_hot], dtype=np.uint8)
    tick = np.zeros(n, dtype=np.int64)
    fill = bounds[:n_hot].copy()
    for j in range(n):
        k = kind[j]
        if k < 0 or k >= n_hot:
            continue
        q = fill[k]
        fill[k] += 1
        order[q] = j
        size = hot_sizes[k]
        at = row_at[k] + (q - bounds[k]) * size
        src = start[j] + 10
        for b in range(min(plen[j], size)):
            rows[at + b] = buf[src + b]
        t0 = at + tick_at[k]
        u = (
            np.int64(rows[t0])
            | np.int64(rows[t0 + 1]) << 8
            | np.int64(rows[t0 + 2]) << 16
            | np.int64(rows[t0 + 3]) << 24
        )
        if tick_ms[k] > 0:
            tick[j] = np.int64(np.rint(u / tick_ms[k]))
        else:
            tick[j] = u
    return kind, order, bounds, rows, row_at, tick


@_jit
def senders(sysid, use, off_clock):
    """The systems of the packets ``use`` in order of appearance, their last packet, their last off the clock."""
    last = np.full(256, -1, dtype=np.int64)
    last_off = np.full(256, -1, dtype=np.int64)
    order = np.empty(256, dtype=np.int64)
    n = 0
    for j in range(sysid.shape[0]):
        if not use[j]:
            continue
        sy = sysid[j]
        if last[sy] < 0:
            order[n] = sy
            n += 1
        last[sy] = j
        if off_clock[j]:
            last_off[sy] = j
    sys_out = order[:n].copy()
    return sys_out, last[sys_out], last_off[sys_out]


# -- entries: the NamedTuple arguments as plain tuples (``kernels.__init__``'s wrappers), rebuilt here -------


@_jit
def enter_own_commands(burst, receiver_kind, receiver_sysid, commands):
    return own_commands(Burst(*burst), receiver_kind, receiver_sysid, OwnCommands(*commands))


@_jit
def enter_sort_burst(burst, known, hot):
    return sort_burst(Burst(*burst), known, HotMessages(*hot))
