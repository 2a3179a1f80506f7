"""MAVSDK 4.x (PyPI ``mavsdk``, the C library through ctypes) as a ground station: it finds an
autopilot within 3 s, its position matches the world, arming succeeds, and the system reads as
disconnected once the heartbeats stop."""

from __future__ import annotations

import time

import pytest

from sim_vehicles.protocol import codec
from tests.gcs.conftest import free_udp_port, swarm_thread

mavsdk = pytest.importorskip("mavsdk")


def test_mavsdk_connects_reads_position_arms_and_notices_the_loss():
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.telemetry import Telemetry

    port = free_udp_port()
    m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        with swarm_thread(scenario="decoy", seed=2, gcs=("127.0.0.1", port), lockstep=False, speedup=5.0) as sw:
            m.add_any_connection(f"udpin://127.0.0.1:{port}")
            t0 = time.monotonic()
            system = m.first_autopilot(3.0)
            assert system is not None and time.monotonic() - t0 < 3.0
            assert system.is_connected()
            i = system.get_system_id() - 1
            assert 0 <= i < 5
            tel = Telemetry(system)
            deadline = time.monotonic() + 3.0
            pos = tel.position()
            while pos.latitude_deg != pos.latitude_deg and time.monotonic() < deadline:  # NaN until the first fix
                time.sleep(0.1)
                pos = tel.position()
            lat, lon = codec.local_to_geodetic(sw.world.allies.pos_m[i])
            assert pos.latitude_deg == pytest.approx(lat[0], abs=2e-7)
            assert pos.longitude_deg == pytest.approx(lon[0], abs=2e-7)
            assert pos.relative_altitude_m == pytest.approx(codec.FLIGHT_ALT_M, abs=0.1)
            Action(system).arm()  # raises ActionError unless ACCEPTED
            deadline = time.monotonic() + 2.5
            while not tel.armed() and time.monotonic() < deadline:  # read from the next HEARTBEAT
                time.sleep(0.1)
            assert tel.armed()
        # the swarm is gone: no more heartbeats
        deadline = time.monotonic() + 8.0
        while system.is_connected() and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not system.is_connected()
    finally:
        m.destroy()
