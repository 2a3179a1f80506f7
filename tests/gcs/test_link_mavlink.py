"""The GCS's MAVLink link against a swarm in a thread: vehicle state, commands and ACKs, parameters,
lost and found, the GCS-loss failsafe, real time, signing, bad input. Loopback only, bounded."""

from __future__ import annotations

import socket
import time

import numpy as np
import pytest

from gcs.link.mavlink import MavlinkLink
from sim_vehicles.errors import LinkError
from sim_vehicles.protocol import codec
from sim_vehicles.vehicles import FS_HOLD, FS_NONE, FS_RTL
from sim_vehicles.world import AllyActions
from tests.gcs.conftest import free_udp_port, swarm_thread

D = codec.dialect()
KEY = bytes(range(32))


def pump_until(link: MavlinkLink, cond, timeout_s: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if cond():
            return True
        link.pump(0.05)
    return cond()


@pytest.fixture
def rt():
    """A real-time swarm (20 ticks/s) and a link to it."""
    port = free_udp_port()
    with swarm_thread(scenario="decoy", seed=3, gcs=("127.0.0.1", port), lockstep=False, speedup=20.0) as sw:
        link = MavlinkLink("decoy", listen=("127.0.0.1", port), quiet=True, realtime=True)
        try:
            yield sw, link
        finally:
            link.close()


def test_every_vehicle_is_seen_with_its_state(rt):
    sw, link = rt
    assert pump_until(link, lambda: link.allies_online() == [1, 2, 3, 4, 5], 3.0)
    for s in range(1, 6):
        v = link.vehicles[s]
        assert v.mav_type == D.MAV_TYPE_QUADROTOR and v.autopilot == D.MAV_AUTOPILOT_ARDUPILOTMEGA
        assert v.mode_name == "GUIDED" and v.armed and v.compid == 1 and v.since_heartbeat_s < 1.5
    assert pump_until(link, lambda: 201 in link.vehicles and link.vehicles[201].autopilot != -1, 2.5)
    assert link.vehicles[201].autopilot == D.MAV_AUTOPILOT_INVALID  # the radar is not an autopilot
    assert link.vehicles[201].compid == codec.PERIPHERAL_COMPID
    assert pump_until(
        link, lambda: "GLOBAL_POSITION_INT" in link.vehicles[1].last and "SYS_STATUS" in link.vehicles[1].last
    )
    ss = link.vehicles[1].last["SYS_STATUS"]
    assert (
        ss.onboard_control_sensors_present & 32
        and ss.onboard_control_sensors_health == ss.onboard_control_sensors_present
    )


def test_commands_are_acknowledged(rt):
    sw, link = rt
    assert pump_until(link, lambda: 2 in link.vehicles and link.vehicles[2].addr is not None)
    assert link.command_long(2, D.MAV_CMD_DO_SET_MODE, (1, codec.MODE_RTL)) == D.MAV_RESULT_ACCEPTED
    assert pump_until(link, lambda: link.vehicles[2].mode_name == "RTL")
    assert link.command_long(2, D.MAV_CMD_DO_SET_MODE, (1, 99)) == D.MAV_RESULT_DENIED
    assert link.command_long(2, D.MAV_CMD_COMPONENT_ARM_DISARM, (1,)) == D.MAV_RESULT_ACCEPTED
    assert link.command_long(2, D.MAV_CMD_COMPONENT_ARM_DISARM, (0,)) == D.MAV_RESULT_DENIED  # in flight
    assert link.command_long(2, D.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, 0, 0, 0, 50)) == D.MAV_RESULT_ACCEPTED
    assert link.command_long(2, D.MAV_CMD_DO_SET_SERVO, (1, 1500)) == D.MAV_RESULT_UNSUPPORTED
    assert link.command_long(2, D.MAV_CMD_REQUEST_MESSAGE, (148,)) == D.MAV_RESULT_ACCEPTED
    assert pump_until(link, lambda: "AUTOPILOT_VERSION" in link.vehicles[2].last)
    assert link.vehicles[2].last["AUTOPILOT_VERSION"].capabilities & D.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert link.command_long(2, D.MAV_CMD_SET_MESSAGE_INTERVAL, (242, 200000)) == D.MAV_RESULT_ACCEPTED
    assert pump_until(link, lambda: "HOME_POSITION" in link.vehicles[2].last)
    assert link.command_long(2, D.MAV_CMD_CUAS_SENSOR, (0, 0.5)) == D.MAV_RESULT_ACCEPTED
    assert pump_until(link, lambda: not sw.world.allies.radar_on[1])
    assert link.command_long(2, D.MAV_CMD_CUAS_EFFECTOR, (0, 1, 0, 0)) == D.MAV_RESULT_ACCEPTED


def test_parameters(rt):
    sw, link = rt
    assert pump_until(link, lambda: 1 in link.vehicles and link.vehicles[1].addr is not None)
    addr = link.vehicles[1].addr
    link._send(addr, [D.MAVLink_param_request_list_message(1, 1)])
    assert pump_until(link, lambda: len(link.vehicles[1].params) >= 8)
    p = link.vehicles[1].params
    assert p["FS_GCS_TIMEOUT"] == 5.0 and p["SYSID_THISMAV"] == 1.0 and p["WPNAV_SPEED"] == 1000.0
    link._send(addr, [D.MAVLink_param_set_message(1, 1, b"FS_GCS_TIMEOUT", 2.5, D.MAV_PARAM_TYPE_REAL32)])
    assert pump_until(link, lambda: link.vehicles[1].params["FS_GCS_TIMEOUT"] == 2.5)
    assert sw.fleet.params[0]["FS_GCS_TIMEOUT"] == 2.5


def test_gcs_loss_failsafe_holds_then_returns_home_then_resumes(rt):
    sw, link = rt
    assert pump_until(link, lambda: link.allies_online() == [1, 2, 3, 4, 5])
    addr = link.vehicles[1].addr
    link._send(
        addr,
        [
            D.MAVLink_param_set_message(1, 1, b"FS_GCS_TIMEOUT", 0.5, 9),
            D.MAVLink_param_set_message(1, 1, b"FS_GCS_HOLD", 0.5, 9),
        ],
    )
    link._next_heartbeat = 0.0
    assert pump_until(link, lambda: sw.fleet.gcs_seen[0] and sw.fleet.params[0]["FS_GCS_HOLD"] == 0.5)
    # move vehicle 1 away from home with a setpoint, then go silent
    link._send(
        addr, [D.MAVLink_set_position_target_local_ned_message(0, 1, 1, 1, 1479, 0, 0, 0, 5.0, 5.0, 0, 0, 0, 0, 0, 0)]
    )
    time.sleep(0.3)
    deadline = time.monotonic() + 3.0
    while sw.fleet.fs[0] != FS_HOLD and time.monotonic() < deadline:
        time.sleep(0.02)
    assert sw.fleet.fs[0] == FS_HOLD and sw.fleet.mode[0] == codec.MODE_BRAKE
    while sw.fleet.fs[0] != FS_RTL and time.monotonic() < deadline + 2.0:
        time.sleep(0.02)
    assert sw.fleet.fs[0] == FS_RTL and sw.fleet.mode[0] == codec.MODE_RTL
    d0 = np.linalg.norm(sw.world.allies.pos_m[0] - sw.world.allies.home_m[0])
    time.sleep(0.3)
    assert np.linalg.norm(sw.world.allies.pos_m[0] - sw.world.allies.home_m[0]) < d0 or d0 < 1e-6
    link._next_heartbeat = 0.0
    assert pump_until(link, lambda: sw.fleet.fs[0] == FS_NONE, 2.0)
    assert sw.fleet.mode[0] == codec.MODE_GUIDED


def test_real_time_steps(rt):
    sw, link = rt
    d0 = link.reset(11)
    n = len(d0.allies)
    cmd = AllyActions.hold(n, 1)
    cmd.speed_ratio[:] = 1.0
    ticks = [d0.status.tick]
    for _ in range(5):
        ticks.append(link.step(cmd).status.tick)
    assert all(b > a for a, b in zip(ticks, ticks[1:]))
    assert np.all(np.linalg.norm(sw.world.allies.vel_m_s, axis=1) > 9.0)


def test_vehicles_lost_within_3_s_and_found_again():
    port, base = free_udp_port(), 30000 + free_udp_port() % 20000
    link = MavlinkLink("decoy", listen=("127.0.0.1", port), quiet=True)
    try:
        with swarm_thread(scenario="decoy", gcs=("127.0.0.1", port), lockstep=True, port_base=base):
            assert pump_until(link, lambda: link.allies_online() == [1, 2, 3, 4, 5], 3.0)
        t0 = time.monotonic()
        assert pump_until(link, lambda: link.allies_online() == [], 4.0)
        assert time.monotonic() - t0 <= 3.5
        with swarm_thread(scenario="decoy", gcs=("127.0.0.1", port), lockstep=True, port_base=base):
            assert pump_until(link, lambda: link.allies_online() == [1, 2, 3, 4, 5], 3.0)
    finally:
        link.close()


def test_lockstep_reset_scenarios_and_errors(udp_port):
    with swarm_thread(scenario="decoy", gcs=("127.0.0.1", udp_port), lockstep=True):
        link = MavlinkLink("default", listen=("127.0.0.1", udp_port), quiet=True, step_timeout_s=0.2, retries=5)
        try:
            d = link.reset(4)  # the swarm switches to the link's scenario
            n = len(d.allies)
            assert 3 <= n <= 6 and link.n_allies == n
            assert link.step(AllyActions.hold(n, 1)).status.tick == 2
            link.scenario_ref = "no-such-scenario"
            with pytest.raises(LinkError, match="refused"):
                link.reset(1)
            assert link.step(AllyActions.hold(n, 1)).status.tick == 3  # still serving the old trial
        finally:
            link.close()


def test_signing_rejects_unsigned_and_replayed_commands_telemetry_still_flows(udp_port):
    with swarm_thread(scenario="decoy", gcs=("127.0.0.1", udp_port), lockstep=True, signing_key=KEY) as sw:
        # without the key: telemetry arrives, commands are refused
        plain = MavlinkLink("decoy", listen=("127.0.0.1", udp_port), quiet=True, step_timeout_s=0.1, retries=2)
        try:
            assert pump_until(plain, lambda: plain.allies_online() == [1, 2, 3, 4, 5], 3.0)
            with pytest.raises(LinkError):
                plain.reset(1)
        finally:
            plain.close()
        rejected = sw.stats()["ignored"]["signing_rejected"]
        assert rejected >= 3
        # signed with the wrong key: refused too
        wrong = codec.Framer(codec.make_mav(255, 190, bytes(32)))
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.sendto(wrong.encode(54005, 0, 99, 1, 0, 250, 250, 1, 1, b"decoy"), sw.clock.sock.getsockname())
        s.close()
        deadline = time.monotonic() + 2.0
        while sw.stats()["ignored"]["signing_rejected"] == rejected and time.monotonic() < deadline:
            time.sleep(0.02)
        assert sw.stats()["ignored"]["signing_rejected"] == rejected + 1
        # with the key: works; a captured command replayed is refused
        link = MavlinkLink("decoy", listen=("127.0.0.1", udp_port), signing_key=KEY)
        sent = []
        link.sock = _Spy(link.sock, sent)
        try:
            d = link.reset(2)
            d = link.step(AllyActions.hold(len(d.allies), 1))
            assert d.status.tick == 2
            before = sw.stats()["ignored"]["replays_rejected"]
            data, addr = sent[-1]
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.sendto(data, addr)
            s.close()
            time.sleep(0.1)
            link.step(AllyActions.hold(len(d.allies), 1))
            assert sw.stats()["ignored"]["replays_rejected"] > before
        finally:
            link.sock = link.sock.sock
            link.close()


class _Spy:
    """A socket that records what it sends."""

    def __init__(self, sock, log):
        self.sock, self.log = sock, log

    def sendto(self, data, addr):
        self.log.append((data, addr))
        return self.sock.sendto(data, addr)

    def __getattr__(self, name):
        return getattr(self.sock, name)


def test_bad_input_is_counted_and_ignored(udp_port):
    with swarm_thread(scenario="decoy", gcs=("127.0.0.1", udp_port), lockstep=True) as sw:
        link = MavlinkLink("decoy", listen=("127.0.0.1", udp_port), quiet=True)
        try:
            d = link.reset(0)
            n = len(d.allies)
            fr = codec.Framer(codec.make_mav(255, 190))
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            a1 = link.vehicles[1].addr
            s.sendto(b"\xfd\x09garbage", a1)  # malformed
            s.sendto(fr.encode(84, 0, 1, 1, 1, 1479, 0, 0, 0, float("nan"), 1.0, 0, 0, 0, 0, 0, 0), a1)  # NaN setpoint
            s.sendto(fr.encode(76, 77, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0), a1)  # for a drone that does not exist
            stranger = codec.Framer(codec.make_mav(123, 1))
            s.sendto(stranger.encode(0, 2, 3, 0, 0, 4, 3), link.address)
            s.sendto(b"\x00\x01\x02", link.address)
            s.close()
            for _ in range(5):
                d = link.step(AllyActions.hold(n, 1))
            c = sw.stats()["ignored"]
            assert c["malformed or unsigned packet"] >= 1
            assert c["NaN setpoint"] == 1
            assert c["command for a drone that does not exist"] == 1
            assert link.counters["packet from an unknown system"] >= 1
            assert link.counters["malformed or badly signed packet"] >= 1
            assert d.status.tick == 6 and np.all(np.isfinite(d.allies.pos_m))
        finally:
            link.close()


def test_clock_request_frames_as_pymavlink_packs_it():
    """The link frames its CUAS_CLOCK requests from field tuples; the bytes are pymavlink's."""
    link = MavlinkLink("decoy", listen=("127.0.0.1", 0), quiet=True)
    try:
        d = link.d
        for kw in ({"seed": 2**63 + 5, "scenario": "overloaded"}, {"tick": 41, "n_commands": 6}, {"seed": None}):
            link.request_id += 7
            mid, fields = link._clock(1 if "scenario" in kw else 0, **kw)
            msg = d.MAVLink_cuas_clock_message(*fields)
            ref = d.MAVLink(None, srcSystem=codec.GCS_SYSID, srcComponent=codec.GCS_COMPID)
            ref.seq = link.mav.seq
            assert link.fr.encode(mid, *fields) == msg.pack(ref)
            assert (msg.request_id, msg.tick, msg.op) == (
                link.request_id,
                kw.get("tick", 0),
                1 if "scenario" in kw else 0,
            )
            assert (msg.seed, msg.has_seed, msg.n_commands) == (
                kw.get("seed") or 0,
                int(kw.get("seed") is not None),
                kw.get("n_commands", 0),
            )
    finally:
        link.close()
