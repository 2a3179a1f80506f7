"""The red link: the scripted attacker (the enemy GCS) flies the enemy drones over MAVLink.

The attacker endpoint and the enemy fleet endpoint are two UDP sockets on loopback inside the
swarm process; our ground station never binds to this link. Each tick the attacker sends
``World.attacker_command()`` as CUAS_FLEET_SETPOINT messages (up to 30 enemies each, NED
float32); the fleet decodes what arrives and that is the ``enemy_vel_m_s`` the world is stepped
with. An enemy whose setpoint did not arrive keeps its last one, like a real vehicle. The enemy
vehicles (sysid = index + 1, up to 250) send HEARTBEATs at 1 Hz of wall time; the attacker sends
its GCS heartbeat.
"""

from __future__ import annotations

import math
import select
import socket
import time

import numpy as np

from sim_vehicles.protocol import codec

MAX_DATAGRAM = 1400


class RedLink:
    """Attacker and enemy fleet, two MAVLink endpoints joined over loopback UDP."""

    def __init__(self, host: str = "127.0.0.1", attacker_port: int = 0) -> None:
        self.d = codec.dialect()
        self.attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.attacker.bind((host, attacker_port))
        self.fleet = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.fleet.bind((host, 0))
        for s in (self.attacker, self.fleet):
            s.setblocking(False)
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.attacker_addr = self.attacker.getsockname()
        self.fleet_addr = self.fleet.getsockname()
        self.mav_attacker = codec.make_mav(255, codec.GCS_COMPID)
        self.mav_fleet = codec.make_mav(1, codec.AUTOPILOT_COMPID)
        self.fr_attacker = codec.Framer(self.mav_attacker)
        self.fr_fleet = codec.Framer(self.mav_fleet, raw_ids=(54007,))
        sp = self.fr_fleet.spec(54007)
        self._ix = tuple(sp.index(n) for n in ("tick", "vn", "ve", "first", "count"))
        self.enemy_vel = np.zeros((0, 2))
        self.heartbeats_seen: dict[int, float] = {}
        self.next_hb = 0.0
        self.messages = 0
        self.bytes = 0

    def reset(self, n_enemies: int) -> None:
        self.enemy_vel = np.zeros((n_enemies, 2))

    def command(self, world) -> np.ndarray:
        """The attacker sends this tick's command; the fleet returns what it received, (E, 2) local."""
        cmd = np.asarray(world.attacker_command(), dtype=np.float64).reshape(-1, 2)
        e = cmd.shape[0]
        if self.enemy_vel.shape[0] != e:
            self.reset(e)
        tick = world.tick
        per = codec.FLEET_PER_MSG
        buf = bytearray()
        datagrams = []
        for first in range(0, e, per):
            c = min(per, e - first)
            vn = cmd[first : first + c, 1].tolist() + [0.0] * (per - c)
            ve = cmd[first : first + c, 0].tolist() + [0.0] * (per - c)
            pkt = self.fr_attacker.encode(54007, tick, vn, ve, first, c)
            if len(buf) + len(pkt) > MAX_DATAGRAM:
                datagrams.append(bytes(buf))
                buf = bytearray()
            buf += pkt
        if buf:
            datagrams.append(bytes(buf))
        for dg in datagrams:
            self.attacker.sendto(dg, self.fleet_addr)
            self.messages += 1
            self.bytes += len(dg)
        self._receive(tick, expect=len(datagrams))
        return self.enemy_vel.copy()

    def _receive(self, tick: int, expect: int, timeout_s: float = 0.05) -> None:
        got = 0
        deadline = None
        while got < expect:
            try:
                data = self.fleet.recv(65536)
            except BlockingIOError:
                now = time.monotonic()
                deadline = deadline or now + timeout_s
                if now >= deadline:
                    return  # lost: the enemies keep their last setpoints
                select.select([self.fleet], [], [], deadline - now)
                continue
            items, _ = self.fr_fleet.parse(data)
            mine = False
            i_tick, i_vn, i_ve, i_first, i_count = self._ix
            for msgid, _, _, t in items:
                if msgid == 54007 and t[i_tick] == tick:
                    mine = True
                    a, c = t[i_first], min(t[i_count], codec.FLEET_PER_MSG)
                    c = max(0, min(c, self.enemy_vel.shape[0] - a))
                    ev = self.enemy_vel  # (east, north) of each enemy whose setpoint is finite
                    for q in range(c):  # element by element: a handful of floats, cheaper than arrays of them
                        vn, ve = t[i_vn + q], t[i_ve + q]
                        if math.isfinite(vn) and math.isfinite(ve):
                            ev[a + q, 0] = ve
                            ev[a + q, 1] = vn
            got += mine

    def heartbeats(self, now_wall: float, world) -> None:
        """1 Hz of wall time: every enemy vehicle and the attacker announce themselves."""
        if now_wall < self.next_hb:
            return
        self.next_hb = now_wall + 1.0
        d = self.d
        e = min(world.n_enemies, 250)
        buf = bytearray()
        for k in range(e):
            self.mav_fleet.srcSystem = k + 1
            alive = bool(world.enemies.functional[k])
            state = d.MAV_STATE_ACTIVE if alive else d.MAV_STATE_FLIGHT_TERMINATION
            pkt = codec.pack(
                self.mav_fleet,
                d.MAVLink_heartbeat_message(
                    d.MAV_TYPE_QUADROTOR, d.MAV_AUTOPILOT_GENERIC, d.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 0, state, 3
                ),
            )
            if len(buf) + len(pkt) > MAX_DATAGRAM:
                self.fleet.sendto(bytes(buf), self.attacker_addr)
                buf = bytearray()
            buf += pkt
        if buf:
            self.fleet.sendto(bytes(buf), self.attacker_addr)
        self.attacker.sendto(
            codec.pack(
                self.mav_attacker,
                d.MAVLink_heartbeat_message(d.MAV_TYPE_GCS, d.MAV_AUTOPILOT_INVALID, 0, 0, d.MAV_STATE_ACTIVE, 3),
            ),
            self.fleet_addr,
        )
        # the attacker reads its vehicles' heartbeats (link up/down of the red GCS)
        while True:
            try:
                data = self.attacker.recv(65536)
            except BlockingIOError:
                break
            msgs, _ = codec.decode_datagram(self.mav_attacker, data)
            for m in msgs:
                if m.get_msgId() == 0:
                    self.heartbeats_seen[m.get_srcSystem()] = now_wall

    def close(self) -> None:
        self.attacker.close()
        self.fleet.close()
