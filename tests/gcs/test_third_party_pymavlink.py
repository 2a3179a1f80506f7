"""A plain pymavlink client (mavutil, common dialect) sees every ally with its own sysid, and a
velocity setpoint moves that drone and no other."""

from __future__ import annotations

import time

import numpy as np
from pymavlink import mavutil

from tests.gcs.conftest import free_udp_port, swarm_thread


def test_pymavlink_client_sees_every_ally_and_moves_one():
    port = free_udp_port()
    with swarm_thread(scenario="decoy", seed=5, gcs=("127.0.0.1", port), lockstep=False, speedup=10.0) as sw:
        conn = mavutil.mavlink_connection(
            f"udpin:127.0.0.1:{port}", source_system=255, source_component=190, dialect="common"
        )
        try:
            seen: dict[int, object] = {}
            lpn: dict[int, object] = {}
            deadline = time.monotonic() + 5.0
            while (len(seen) < 5 or len(lpn) < 5) and time.monotonic() < deadline:
                m = conn.recv_match(type=["HEARTBEAT", "LOCAL_POSITION_NED"], blocking=True, timeout=0.2)
                if m is None:
                    continue
                s = m.get_srcSystem()
                if m.get_type() == "HEARTBEAT" and m.autopilot == mavutil.mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA:
                    seen[s] = m
                    assert m.get_srcComponent() == 1
                elif m.get_type() == "LOCAL_POSITION_NED":
                    lpn[s] = m
            assert sorted(seen) == [1, 2, 3, 4, 5]
            assert sorted(lpn) == [1, 2, 3, 4, 5]
            before = sw.world.allies.pos_m.copy()
            for s in range(1, 6):  # telemetry is the world's position (NED: x north, y east)
                assert abs(lpn[s].x - before[s - 1, 1]) < 1.0 and abs(lpn[s].y - before[s - 1, 0]) < 1.0
            mask = 0b0000_0101_1100_0111  # velocity and yaw rate only
            t_end = time.monotonic() + 1.5
            while time.monotonic() < t_end:
                conn.mav.set_position_target_local_ned_send(
                    0, 3, 1, mavutil.mavlink.MAV_FRAME_LOCAL_NED, mask, 0, 0, 0, 8.0, 0.0, 0, 0, 0, 0, 0, 0
                )
                conn.recv_match(blocking=True, timeout=0.1)
            after = sw.world.allies.pos_m.copy()
            moved = np.linalg.norm(after - before, axis=1)
            assert moved[2] > 40.0  # 8 m/s north for ~15 ticks
            assert after[2, 1] - before[2, 1] > 40.0 and abs(after[2, 0] - before[2, 0]) < 1.0
            assert np.all(np.delete(moved, 2) < 1e-9)
        finally:
            conn.close()
