"""What the link sends: datagrams, the GCS heartbeat, COMMAND_LONG with its ACK, and each tick's
commands to every vehicle, framed in one call (``Sender``, a part of ``MavlinkLink``).
"""

from __future__ import annotations

import socket
import time

import numpy as np

from sim_vehicles.errors import LinkError
from sim_vehicles.protocol import codec
from sim_vehicles.world import AllyActions

TYPE_MASK_VELOCITY = 1 | 2 | 4 | 64 | 128 | 256 | 1024  # ignore position, acceleration, yaw; use velocity and yaw rate
MAX_DATAGRAM = 1400


class Sender:
    """``MavlinkLink``'s sending side (its counters are set up by ``MavlinkLink.__init__``)."""

    def _send(self, addr, msgs: list, sock: socket.socket | None = None) -> None:
        sock = sock or self.sock
        buf = b""
        fr = self.fr
        for m in msgs:
            p = fr.encode(m[0], *m[1]) if type(m) is tuple else fr.pack(m)
            if buf and len(buf) + len(p) > MAX_DATAGRAM:
                self._sendto(sock, buf, addr)
                buf = b""
            buf += p
        if buf:
            self._sendto(sock, buf, addr)
        self.messages_sent += len(msgs)

    def _sendto(self, sock: socket.socket, data, addr) -> None:
        """Every datagram the link sends goes through here."""
        sock.sendto(data, addr)
        self.bytes_sent += len(data)
        self.datagrams_sent += 1

    def _heartbeat(self) -> None:
        now = time.monotonic()
        if now < self._next_heartbeat:
            return
        self._next_heartbeat = now + 1.0
        d = self.d
        hb = d.MAVLink_heartbeat_message(d.MAV_TYPE_GCS, d.MAV_AUTOPILOT_INVALID, 0, 0, d.MAV_STATE_ACTIVE, 3)
        for v in list(self.vehicles.values()):
            if v.addr is not None and v.link_up:
                self._send(v.addr, [hb])

    def command_long(
        self,
        sysid: int,
        command: int,
        params=(0, 0, 0, 0, 0, 0, 0),
        *,
        timeout_s: float = 0.5,
        retries: int = 3,
        component: int = codec.AUTOPILOT_COMPID,
    ) -> int | None:
        """Send a COMMAND_LONG and wait for its ACK (bounded retries); the MAV_RESULT or None."""
        v = self.vehicles.get(sysid)
        if v is None or v.addr is None:
            raise LinkError(f"no vehicle with sysid {sysid}")
        p = list(params) + [0.0] * (7 - len(params))
        for attempt in range(retries + 1):
            self._acks.pop((sysid, command), None)
            msg = self.d.MAVLink_command_long_message(sysid, component, command, attempt, *p)
            self._send(v.addr, [msg])
            deadline = time.monotonic() + timeout_s
            while time.monotonic() < deadline:
                self.pump(min(0.02, deadline - time.monotonic()))
                if (sysid, command) in self._acks:
                    return self._acks.pop((sysid, command))
        return None

    def send(self, commands: AllyActions) -> int:
        """Real time: send this tick's commands at once; returns the tick they answer (the next one
        comes from ``wait_tick(after=it)``, meanwhile the caller does its bookkeeping)."""
        if self.tick is None:
            raise LinkError("MavlinkLink.send before reset")
        if not self.realtime:
            raise LinkError("MavlinkLink.send: the swarm runs lockstep (step sends and advances)")
        self._send_commands(self._plan_commands(commands))
        return self.tick

    def _plan_commands(self, commands: AllyActions) -> tuple:
        """The tick's commands for every vehicle heard (``_command_plan``)."""
        k = self.tick
        p = self.scenario.params
        w = codec.command_wire(commands, p.v_sr_max_m_s, p.v_as_max_rad_s)
        # every vehicle's commands, framed in one call: per ally SET_POSITION_TARGET_LOCAL_NED and
        # CUAS_ALLY_COMMAND, per radar CUAS_SENSOR_COMMAND, each vehicle's in one datagram
        addrs, ix, gx = [], [], []
        for i in range(min(self.n_allies, len(w["vn"]))):
            v = self.vehicles.get(i + 1)
            if v is not None and v.addr is not None:
                addrs.append(v.addr)
                ix.append(i)
        for g in range(min(self.n_sensors, len(w["gr_rate"]))):
            v = self.vehicles.get(codec.SENSOR_SYSID_BASE + 1 + g)
            if v is not None and v.addr is not None:
                addrs.append(v.addr)
                gx.append(g)
        return self._command_plan(k, w, np.array(ix, dtype=np.int64), np.array(gx, dtype=np.int64), addrs)

    def _command_plan(self, k: int, w: dict, ix: np.ndarray, gx: np.ndarray, addrs: list) -> tuple:
        """The tick's commands as payloads in one buffer, laid out for ``codec.frame_batch``:
        per ally (``ix``) SET_POSITION_TARGET_LOCAL_NED then CUAS_ALLY_COMMAND, per radar (``gx``)
        CUAS_SENSOR_COMMAND; the layout and the constant fields are kept while the vehicles do
        not change, only this tick's values are written."""
        key = (ix.tobytes(), gx.tobytes())
        lay = self._plan_cache.get(key)
        if lay is None:
            lay = self._plan_cache[key] = self._plan_layout(ix, gx)
        sp, ac, sc, payload, pstart, psize, msgid, group = lay
        sp["time_boot_ms"] = codec.tick_ms(k, self.dt_s)
        sp["vx"], sp["vy"], sp["yaw_rate"] = w["vn"][ix], w["ve"][ix], w["yaw_rate"][ix]
        ac["tick"] = k
        ac["eo_rate"], ac["flags"] = w["eo_rate"][ix], w["flags"][ix]
        if gx.size:
            sc["tick"] = k
            sc["rate"] = w["gr_rate"][gx]
        return addrs, msgid, payload, pstart, psize, group

    def _plan_layout(self, ix: np.ndarray, gx: np.ndarray) -> tuple:
        fr = self.fr
        n, g = ix.shape[0], gx.shape[0]
        d84, d03, d04 = fr.spec(84).dtype, fr.spec(54003).dtype, fr.spec(54004).dtype
        z84, z03, z04 = d84.itemsize, d03.itemsize, d04.itemsize
        payload = np.zeros(n * (z84 + z03) + g * z04, dtype=np.uint8)
        sp = payload[: n * z84].view(d84)
        ac = payload[n * z84 : n * (z84 + z03)].view(d03)
        sc = payload[n * (z84 + z03) :].view(d04)
        sp["target_system"], sp["target_component"] = ix + 1, codec.AUTOPILOT_COMPID
        sp["coordinate_frame"], sp["type_mask"] = 1, TYPE_MASK_VELOCITY
        ac["target_system"], ac["target_component"] = ix + 1, codec.AUTOPILOT_COMPID
        sc["target_system"], sc["target_component"] = codec.SENSOR_SYSID_BASE + 1 + gx, codec.PERIPHERAL_COMPID
        r = np.arange(n)
        pstart = np.concatenate(
            (np.stack((r * z84, n * z84 + r * z03), axis=1).reshape(-1), n * (z84 + z03) + np.arange(g) * z04)
        ).astype(np.int64)
        psize = np.concatenate((np.tile([z84, z03], n), np.full(g, z04))).astype(np.int64)
        msgid = np.concatenate((np.tile([84, 54003], n), np.full(g, 54004))).astype(np.int64)
        group = np.concatenate((np.repeat(r, 2), n + np.arange(g))).astype(np.int64)
        return sp, ac, sc, payload, pstart, psize, msgid, group

    def _send_commands(self, plan: tuple) -> None:
        addrs, msgid, payload, pstart, psize, group = plan
        if not addrs:
            return
        buf, _, dgrams = codec.frame_batch(
            [self.fr],
            np.zeros(msgid.shape[0], dtype=np.int64),
            msgid,
            payload,
            pstart,
            psize,
            MAX_DATAGRAM,
            group=group,
        )
        view = memoryview(buf)
        for lo, hi, e in dgrams:
            self._sendto(self.sock, view[lo:hi], addrs[e])
        self.messages_sent += msgid.shape[0]
