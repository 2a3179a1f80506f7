"""The red link: the attacker's commands reach the enemy fleet over loopback MAVLink."""

from types import SimpleNamespace

import numpy as np
import pytest

from sim_vehicles.inproc import InprocLink
from sim_vehicles.redlink import RedLink
from sim_vehicles.scenario import load_scenario
from sim_vehicles.world import AllyActions


@pytest.mark.parametrize("scenario", ["decoy", "overloaded"])
def test_the_fleet_receives_the_attackers_commands_as_float32(scenario):
    """Every enemy gets the attacker's (east, north) command, as float32 keeps it (one message
    per 30 enemies, in one datagram a tick while they fit)."""
    link = InprocLink(load_scenario(scenario))
    link.reset(3)
    w = link.world
    red = RedLink()
    try:
        for _ in range(5):
            want = np.asarray(w.attacker_command(), dtype=np.float64).reshape(-1, 2)
            got = red.command(w)
            assert got.shape == want.shape == (w.n_enemies, 2)
            np.testing.assert_array_equal(got, want.astype(np.float32).astype(np.float64))
            link.step(AllyActions.hold(len(w.allies.pos_m), len(w.params.p_gr_m)))
        assert red.messages == 5
    finally:
        red.close()


def test_an_enemy_whose_setpoint_is_not_finite_keeps_its_last_one():
    red = RedLink()
    try:
        cmd = np.array([[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]])
        world = SimpleNamespace(tick=1, attacker_command=lambda: cmd)
        np.testing.assert_array_equal(red.command(world), cmd)
        bad = cmd * 2
        bad[1, 0], bad[2, 1] = np.nan, np.inf
        world = SimpleNamespace(tick=2, attacker_command=lambda: bad)
        np.testing.assert_array_equal(red.command(world), [[2.0, 4.0], [3.0, 4.0], [5.0, 6.0]])
    finally:
        red.close()
