"""What the link receives: the sockets read, datagrams queued and handled in bursts (in bulk
for a large one), the per-tick messages filed into their ticks' batches, the other messages
into the vehicle table (``Receiver``, a part of ``MavlinkLink``).
"""

from __future__ import annotations

import select
import time

import numpy as np

from gcs.link.batches import _Batch
from gcs.link.wire import (
    ALLY_TICK_AT,
    HOT_IDS,
    HOT_TICK_AT,
    ID_ACK,
    ID_ALLY,
    ID_ATTITUDE,
    ID_DET,
    ID_HEARTBEAT,
    ID_LPN,
    ID_PARAM_VALUE,
    ID_SCENARIO,
    ID_SENSOR,
    ID_STATUS,
    Status,
)
from sim_vehicles.protocol import codec

BURST_POLL_S = 0.0003  # while a batch arrives, how often the main socket is read
BULK_MIN = 10  # datagrams in a burst from which the bulk receive path costs less (machine A: ~10)


class Receiver:
    """``MavlinkLink``'s receiving side (its sockets and queues are set up by ``MavlinkLink.__init__``)."""

    def pump(self, timeout_s: float = 0.0) -> int:
        """Receive and handle everything that arrives within ``timeout_s``; returns datagrams read."""
        deadline = time.monotonic() + timeout_s
        self._heartbeat()
        while True:
            n = self._read_sock()
            if n or self._pending:
                self._flush()
            if n:
                return n  # drained what had arrived
            left = deadline - time.monotonic()
            if left <= 0:
                return n
            select.select([self.sock], [], [], min(left, 0.5))
            self._heartbeat()

    def _wait_ctrl(self, timeout_s: float) -> None:
        """Wait for the clock's reply on the control socket and queue it (the next ``pump``
        handles it with the rest of the batch).

        Direct link: the batch's datagrams reach the main socket before the status that closes
        it. The first of them wakes us; from then on the main socket is read every
        ``BURST_POLL_S`` (a sleep on the control socket alone, so the datagrams do not wake us
        one by one) and what was read is handled in bulk once ``bulk_min`` datagrams wait,
        while the swarm is still sending the rest: when the status comes, most of the batch is
        filed. A batch of fewer datagrams than ``bulk_min`` (a small swarm) is handled datagram by
        datagram as it arrives instead, each wakes us: the swarm is still sending the rest, so by
        the time the status comes the batch is filed but for its last datagrams. Through a proxy
        the status may come to the main socket: then both are watched."""
        deadline = time.monotonic() + timeout_s
        ctrl, sock = self.ctrl, self.sock
        burst = False
        small = self.n_allies + self.n_sensors + 1 < self.bulk_min
        while True:
            try:
                data, addr = ctrl.recvfrom(65536)
                break
            except BlockingIOError:
                pass
            left = deadline - time.monotonic()
            if left <= 0:
                return
            if not self._status_on_ctrl:
                r, _, _ = select.select([ctrl, sock], [], [], left)
                if ctrl not in r:
                    return
                continue
            if not burst:
                r = self._busy.wait(self._either, left)
                if not r:
                    return
                burst = sock in r
                continue
            self._read_sock()
            if small:
                self._flush()
                self._busy_burst.wait(self._either, left)
                continue
            if len(self._pending) >= self.bulk_min:
                self._flush()  # then straight on: more will have come meanwhile
                continue
            select.select([ctrl], [], [], min(left, BURST_POLL_S))
        self._datagram(data, addr, clock=True)
        while True:
            try:
                data, addr = ctrl.recvfrom(65536)
            except BlockingIOError:
                break
            self._datagram(data, addr, clock=True)

    def _read_sock(self) -> int:
        """Queue every datagram waiting at the main socket (through ``_datagram``, where every
        received datagram goes); returns how many."""
        recv, queue = self.sock.recvfrom, self._datagram
        n = 0
        while True:
            try:
                data, addr = recv(65536)
            except BlockingIOError:
                return n
            queue(data, addr)
            n += 1

    def _datagram(self, data: bytes, addr, clock: bool = False) -> None:
        """A received datagram: queued, handled with the others of its burst by ``_flush``."""
        self._pending.append((data, addr, clock))
        if len(data) > 2 and data[2] & 1:
            self.signed_in += 1

    def _flush(self) -> None:
        """Handle the queued datagrams. A burst of ``bulk_min`` or more (a lockstep tick of a
        large swarm): all their packets found and checked in one compiled call
        (``kernels.scan_datagrams``, the rules of ``Framer.parse``), the per-tick messages filed
        in bulk, everything else one by one (``_handle``). A smaller one datagram by datagram
        (``_datagram_one``). Both leave the same state (``tests/gcs/test_link_receive.py``)."""
        pend = self._pending
        if not pend:
            return
        self._pending = []
        self.datagrams_received += len(pend)
        if len(pend) < self.bulk_min:  # a small burst costs less datagram by datagram
            for data, addr, clock in pend:
                self.bytes_received += len(data)
                self._datagram_one(data, addr, clock)
            return
        burst = codec.scan_burst([p[0] for p in pend], [self.fr] * len(pend))
        blob, buf, start, plen, msgid, sysid, compid, signed, dgram, bad, ok = burst
        self.bytes_received += len(blob)
        k = codec.framing_kernels()
        for d in np.flatnonzero(bad).tolist():
            addr = pend[d][1]
            self._bump("malformed or badly signed packet", f"from {addr[0]}:{addr[1]}")
        s = sysid
        known = self._known(s)
        # each system's packets must come from the address that speaks for it (``_claim``): one
        # claim per datagram and system, in arrival order; off the clock's socket only (replies to us)
        clock = [p[2] for p in pend]  # per datagram: came on the clock's socket
        off_clock = ~np.array(clock, dtype=bool)[dgram]  # per packet
        okd = np.flatnonzero(ok & known & off_clock)
        foreign = None  # per packet: from an address that may not speak for its system
        if okd.size:
            pair = dgram * 256 + sysid
            keys, at = np.unique(pair[okd], return_index=True)
            now = time.monotonic()
            refused = [kk for kk in keys[np.argsort(at)].tolist() if not self._claim(kk & 255, pend[kk >> 8][1], now)]
            if refused:
                foreign = np.isin(pair, refused)
                known = known & ~foreign
        tm = self.dt_s * 1000.0  # LPN and ATTITUDE carry their tick as time_boot_ms
        hot = codec.HotMessages(HOT_IDS, self._hot_sizes, HOT_TICK_AT, np.array([tm, tm, 0.0, 0.0, 0.0]))
        kind, order, hb, rows, row_at, tick = k.sort_burst(burst, known, hot)
        n_ok = int(ok.sum())
        if n_ok == len(kind) and not (~known).any() and hb[-1] == len(kind):  # the common burst: all good, all hot
            other = ()
        else:
            for j in np.flatnonzero(kind == -2).tolist():
                if foreign is None or not foreign[j]:  # those were counted by _claim
                    self._unknown(int(sysid[j]))
            other = np.flatnonzero(kind == len(HOT_IDS)).tolist()
        # the sender of each system: its component and (off the clock's socket) its address
        # (the last packet of each system gives both; systems in the order they first appear)
        sys_l, last, last_off = k.senders(s, kind >= 0, off_clock)
        vehicles = self.vehicles
        for sy, co, d in zip(
            sys_l.tolist(), compid[last].tolist(), np.where(last_off >= 0, dgram[last_off], -1).tolist()
        ):
            v = vehicles.get(sy) or self.vehicle(sy)
            v.compid = co
            if d >= 0:
                v.addr = pend[d][1]
        hbl, ral = hb.tolist(), row_at.tolist()
        for h, mid in enumerate(HOT_IDS.tolist()):
            lo, hi = hbl[h], hbl[h + 1]
            if hi > lo:
                sel = order[lo:hi]
                size = int(self._hot_sizes[h])
                self._file(mid, rows[ral[h] : ral[h + 1]].reshape(hi - lo, size), s[sel].tolist(), tick[sel].tolist())
        decode_failed = 0
        for j in other:
            mid, sy, p = int(msgid[j]), int(sysid[j]), int(plen[j])
            value = self.fr.value_at(blob, int(start[j]), mid, p, 12 + p + (13 if signed[j] else 0))
            if value is None:
                decode_failed += 1
                addr = pend[int(dgram[j])][1]
                self._bump("malformed or badly signed packet", f"from {addr[0]}:{addr[1]}")
                continue
            self._handle(mid, sy, value, clock[int(dgram[j])])
        self.messages_received += n_ok - decode_failed

    def _datagram_one(self, data: bytes, addr, clock: bool) -> None:
        items, bad = self.fr.parse(data)
        if bad:
            self._bump("malformed or badly signed packet", f"from {addr[0]}:{addr[1]}")
        self.messages_received += len(items)
        last_s = v = None  # a datagram's packets come from one system: looked up once
        last_t = b_t = None  # and mostly of one tick: its batch looked up once
        refused = ()  # systems this address may not speak for (``_claim``, once per datagram and system)
        for mid, s, comp, m in items:
            if s != last_s:
                if not self._known(s):
                    self._unknown(s)
                    continue
                if s in refused:
                    continue
                if not clock and not self._claim(s, addr, time.monotonic()):
                    refused = (*refused, s)
                    continue
                v = self.vehicles.get(s)
                if v is None:
                    v = self.vehicle(s)
                last_s = s
            v.compid = comp
            if mid == ID_LPN or mid == ID_ATTITUDE:  # payload bytes: time_boot_ms first
                t = int(round(int.from_bytes(m[:4], "little") / (self.dt_s * 1000.0)))
                if t != last_t:
                    b_t, last_t = self._batch(t), t
                b = b_t
                if mid == ID_LPN:
                    b.lpn[s] = m
                    v.last["LOCAL_POSITION_NED"] = m
                else:
                    b.att[s] = m
                    v.last["ATTITUDE"] = m
            elif mid == ID_DET or mid == ID_ALLY or mid == ID_SENSOR:
                at = ALLY_TICK_AT if mid == ID_ALLY else 0
                t = m[0] if mid == ID_SENSOR else int.from_bytes(m[at : at + 4], "little")
                if t != last_t:
                    b_t, last_t = self._batch(t), t
                b = b_t
                if mid == ID_DET:
                    b.det[(s, m[self._det_part_at])] = m
                elif mid == ID_ALLY:
                    b.ally[s] = m
                else:
                    b.sensor[s] = m
            else:
                self._handle(mid, s, m, clock)

    def _file(self, mid: int, rows: np.ndarray, keys: list, ticks: list) -> None:
        """Per-tick messages (payload rows of one message id from systems ``keys``, in arrival
        order) into the batches of their ticks; a repeated message replaces the earlier one."""
        n, size = rows.shape
        if mid == ID_SENSOR:
            values = rows.reshape(-1).view(self.fr.spec(mid).dtype).tolist()  # wire-order tuples
        else:
            blob = rows.tobytes()
            values = [blob[q : q + size] for q in range(0, n * size, size)]
        if mid == ID_DET:
            keys = list(zip(keys, rows[:, self._det_part_at].tolist()))
        elif mid == ID_LPN or mid == ID_ATTITUDE:
            name = "LOCAL_POSITION_NED" if mid == ID_LPN else "ATTITUDE"
            vehicles = self.vehicles
            for sy, val in dict(zip(keys, values)).items():
                vehicles[sy].last[name] = val
        first = ticks[0]
        one_tick = ticks.count(first) == n
        for t in [first] if one_tick else sorted(set(ticks)):
            b = self._batch(t)
            slot = {ID_LPN: b.lpn, ID_ATTITUDE: b.att, ID_ALLY: b.ally, ID_DET: b.det, ID_SENSOR: b.sensor}[mid]
            if one_tick:
                slot.update(zip(keys, values))
            else:
                slot.update((key, val) for key, val, x in zip(keys, values, ticks) if x == t)

    def _batch(self, tick: int) -> _Batch:
        b = self._batches.get(tick)
        if b is None:
            b = self._batches[tick] = _Batch()
        return b

    def _handle(self, mid: int, s: int, m, clock: bool) -> None:
        """One message that is not a per-tick one (its sender is already noted by ``_flush``)."""
        v = self.vehicles.get(s)
        if v is None:
            v = self.vehicle(s)
        if mid == ID_STATUS:
            st = Status(*[m[k] for k in self._ix_status])
            if st.request_id:  # a reply to one of our requests
                self._status_on_ctrl = clock
                self._status[st.request_id] = st
            elif st.key == self.trial_key:  # a tick the swarm made by itself (real time)
                self._rt_status[st.tick] = st
                self._rt_arrived[st.tick] = time.monotonic()
                if len(self._rt_arrived) > 64:
                    for t in [t for t in self._rt_arrived if t not in self._rt_status]:
                        del self._rt_arrived[t]
            elif self._newer(st.key):  # a new swarm's first batch, or a trial someone else started
                if self._next is None or self._next[0] != st.key:
                    self._next = (st.key, {})
                ticks = self._next[1]
                ticks[st.tick] = st
                for t in [t for t in ticks if t < st.tick - 4]:
                    del ticks[t]
            else:
                self.stale_statuses += 1
        elif mid == ID_SCENARIO:
            self._announcement(m, v.addr)
        elif mid == ID_HEARTBEAT:
            v.last_heartbeat = time.monotonic()
            v.mav_type, v.autopilot = m.type, m.autopilot
            v.mode, v.system_status = m.custom_mode, m.system_status
            v.armed = bool(m.base_mode & 128)
        elif mid == ID_ACK:
            self._acks[(s, m.command)] = m.result
        elif mid == ID_PARAM_VALUE:
            pid = m.param_id.decode() if isinstance(m.param_id, bytes) else m.param_id
            v.params[pid.rstrip("\x00")] = m.param_value
        else:
            v.last[m.msgname] = m
