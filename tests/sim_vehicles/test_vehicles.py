"""The vehicles' GLOBAL_POSITION_INT, computed for all allies at once, is byte for byte the per-vehicle formula."""

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from sim_vehicles.protocol import codec
from sim_vehicles.scenario import load_scenario
from sim_vehicles.vehicles import GLOBAL_POSITION_INT, AllyAutopilots, Counters
from sim_vehicles.world import World


def _one(world, i):
    """The per-vehicle formula the stream used before (the reference)."""
    a = world.allies
    lat, lon = codec.local_to_geodetic(a.pos_m[i])
    hdg = int(round(math.degrees(float(codec.heading_to_yaw(a.heading_rad[i]))) * 100)) % 36000
    return (
        codec.tick_ms(world.tick, world.params.dt_s),
        int(round(lat[0] * 1e7)),
        int(round(lon[0] * 1e7)),
        int((codec.ORIGIN_ALT_M + codec.FLIGHT_ALT_M) * 1000),
        int(codec.FLIGHT_ALT_M * 1000),
        int(round(a.vel_m_s[i, 1] * 100)),
        int(round(a.vel_m_s[i, 0] * 100)),
        0,
        hdg,
    )


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), grid=st.booleans())
def test_global_positions_of_all_allies_are_the_per_vehicle_messages(seed, grid):
    d = codec.dialect()
    world = World(load_scenario("overloaded"), seed=seed)
    rng = np.random.default_rng(seed)
    n = world.n_allies
    a = world.allies
    a.pos_m = rng.normal(size=(n, 2)) * 3000
    a.heading_rad = rng.uniform(-4, 4, size=n)
    a.vel_m_s = rng.normal(size=(n, 2)) * 10
    if grid:  # values on rounding boundaries: .5 cm/s, headings at the wrap
        a.vel_m_s = np.round(a.vel_m_s * 200) / 200
        a.heading_rad[: n // 2] = np.pi / 2 - np.pi * rng.choice([-1.0, 1.0], size=n // 2)
    fleet = AllyAutopilots(d, world, Counters(), lockstep=True)
    fr = codec.Framer(d.MAVLink(None, srcSystem=1, srcComponent=1))
    values = fleet.global_positions()
    for i in range(n):
        assert values[i] == _one(world, i)
        m = fleet.message(i, GLOBAL_POSITION_INT)
        fr.mav.seq = 7
        packed = fr.pack(m)
        fr.mav.seq = 7
        assert packed == fr.encode(GLOBAL_POSITION_INT, *values[i])
