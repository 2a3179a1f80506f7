"""The swarm's bulk intake (``Swarm._intake``) against the datagram-by-datagram path.

``reference_drain`` reads an endpoint's datagrams and hands each to ``Swarm._datagram``
(``Framer.parse`` and one ``_handle`` per message), as small bursts are handled; the bulk path
is forced for every burst here (``BULK_MIN = 0``). Two swarms of the same world get the same datagrams at the same
endpoints: per-tick setpoints and commands (to their own vehicle and to others, with NaN, bad
frames and repeats), sensor commands, mode changes and arming between them, parameter requests,
packets from unknown or damaged senders, unsigned and signed. Both must leave the same vehicles
(modes, setpoints, commands, effectors), radar rates, counters and peers.
"""

from __future__ import annotations

import math
import socket
import time

import numpy as np
import pytest

from sim_vehicles import swarm_intake
from sim_vehicles.protocol import codec
from sim_vehicles.swarm import Swarm, SwarmConfig

KEY = bytes(range(32))


def reference_drain(self, ep) -> None:
    while True:
        try:
            data, addr = ep.sock.recvfrom(65536)
        except (BlockingIOError, InterruptedError):
            return
        self._datagram(ep, data, addr)


def _state(sw: Swarm):
    f = sw.fleet
    arrays = {
        k: getattr(f, k).copy()
        for k in (
            "mode",
            "armed",
            "sp_vn",
            "sp_ve",
            "sp_yaw_rate",
            "sp_time_s",
            "sp_stamp_ms",
            "cmd_tick",
            "eo_rate",
            "radar_on",
            "fire",
        )
    }
    return (
        arrays,
        [dict(p) for p in f.params],
        sw.gr_rate.copy(),
        sw.gr_cmd_tick.copy(),
        dict(sw.counters.counts),
        [sorted(ep.peers) for ep in sw.allies + sw.sensors],
    )


def _equal(a, b) -> bool:
    (fa, pa, ga, ta, ca, na), (fb, pb, gb, tb, cb, nb) = a, b
    same = all(np.array_equal(fa[k], fb[k], equal_nan=True) for k in fa)
    return same and pa == pb and np.array_equal(ga, gb) and np.array_equal(ta, tb) and ca == cb and na == nb


def _burst(rng, fr: codec.Framer, d, n: int, g: int, tick: int, t_ms: int) -> list[tuple[str, int, bytes]]:
    """Datagrams ``(kind, index, bytes)`` for the endpoints of the swarm."""
    out = []
    for i in range(n):
        pk = b""
        for _ in range(int(rng.integers(1, 4))):
            r = rng.random()
            target = i + 1 if rng.random() < 0.85 else int(rng.choice([0, (i + 1) % n + 1, 77]))
            if r < 0.45:
                vx = float("nan") if rng.random() < 0.05 else float(rng.normal())
                frame = 1 if rng.random() < 0.93 else 8
                mask = 1479 if rng.random() < 0.9 else int(rng.choice([1479 | 8, 1479 | 16 | 8, 3527]))
                pk += fr.encode(
                    84,
                    t_ms,
                    target,
                    1,
                    frame,
                    mask,
                    0.0,
                    0.0,
                    0.0,
                    vx,
                    float(rng.normal()),
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                    float(rng.normal()),
                )
            elif r < 0.85:
                eo = float("nan") if rng.random() < 0.05 else float(rng.uniform(-1, 1))
                pk += fr.encode(54003, tick, eo, target, 1, int(rng.integers(0, 32)))
            elif r < 0.9:
                mode = int(rng.choice([codec.MODE_GUIDED, codec.MODE_LOITER, codec.MODE_RTL, 99]))
                pk += fr.pack(
                    d.MAVLink_command_long_message(target, 1, d.MAV_CMD_DO_SET_MODE, 0, 1, mode, 0, 0, 0, 0, 0)
                )
            elif r < 0.95:
                pk += fr.pack(d.MAVLink_param_request_read_message(target, 1, b"FS_GCS_TIMEOUT", -1))
            elif r < 0.975:
                pk += fr.pack(
                    d.MAVLink_set_mode_message(target, 1, int(rng.choice([codec.MODE_GUIDED, codec.MODE_BRAKE])))
                )
            else:  # a radar's command at an ally's endpoint (to the ally, or routed to the radar)
                to = int(rng.choice([0, i + 1, codec.SENSOR_SYSID_BASE + 1]))
                pk += fr.encode(54004, tick, float(rng.uniform(-2, 2)), to, 158)
        if rng.random() < 0.05:  # damage
            b = bytearray(pk)
            b[int(rng.integers(0, len(b)))] ^= int(rng.integers(1, 256))
            pk = bytes(b)
        out.append(("ally", i, pk))
    for k in range(g):
        rate = float("nan") if rng.random() < 0.1 else float(rng.uniform(-2, 2))
        pk = fr.encode(54004, tick, rate, codec.SENSOR_SYSID_BASE + 1 + k, 158)
        if rng.random() < 0.2:  # an ally's commands at a radar's endpoint
            to = int(rng.choice([0, codec.SENSOR_SYSID_BASE + 1 + k, 1]))
            pk += fr.encode(54003, tick, float(rng.uniform(-1, 1)), to, 1, int(rng.integers(0, 32)))
            pk += fr.encode(84, t_ms, to, 1, 1, 1479, 0.0, 0.0, 0.0, 0.5, 0.25, 0.0, 0.0, 0.0, 0.0, 0.0, 0.1)
        out.append(("sensor", k, pk))
    if rng.random() < 0.3:
        out.append(("ally", 0, bytes(rng.integers(0, 256, 40, dtype=np.uint8))))
    return out


@pytest.mark.parametrize("key", [None, KEY], ids=["unsigned", "signed"])
def test_bulk_intake_leaves_the_state_of_message_by_message_handling(key, monkeypatch):
    monkeypatch.setattr(swarm_intake, "BULK_MIN", 0)
    rng = np.random.default_rng(3)
    cfg = dict(scenario="decoy", seed=1, gcs=("127.0.0.1", 9), quiet=True, signing_key=key)
    new, ref = Swarm(SwarmConfig(**cfg)), Swarm(SwarmConfig(**cfg))
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", 0))
    gcs.setblocking(False)
    fr = codec.Framer(codec.make_mav(codec.GCS_SYSID, codec.GCS_COMPID, key))
    d = codec.dialect()
    try:
        n, g = new.world.n_allies, new.world.n_gr
        for rnd in range(60):
            tick = new.world.tick
            for kind, i, data in _burst(rng, fr, d, n, g, tick, codec.tick_ms(tick, new.dt_s)):
                for sw in (new, ref):
                    eps = sw.allies if kind == "ally" else sw.sensors
                    gcs.sendto(data, eps[i].sock.getsockname())
            time.sleep(0.002)
            new._drain_all(new.sensors[:g] + new.allies[:n])
            for ep in ref.sensors[:g] + ref.allies[:n]:
                reference_drain(ref, ep)
            a, b = _state(new), _state(ref)
            a[0]["sp_time_s"], b[0]["sp_time_s"] = np.isfinite(a[0]["sp_time_s"]), np.isfinite(b[0]["sp_time_s"])
            assert _equal(a, b), f"round {rnd}"
            if rnd % 10 == 9:
                for sw in (new, ref):
                    sw._tick(0)
            while True:  # replies (parameters, acks) to the GCS socket: not compared
                try:
                    gcs.recv(65536)
                except BlockingIOError:
                    break
        counts = new.counters.counts
        assert counts.get("NaN setpoint") and counts.get("NaN command") and counts.get("unsupported setpoint")
        assert counts.get("malformed or unsigned packet") and math.isfinite(new.fleet.sp_vn.sum())
    finally:
        new.close()
        ref.close()
        gcs.close()
