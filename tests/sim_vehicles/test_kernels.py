"""The compiled sensing and intake (``sim_vehicles.kernels``) against their readable references, bit for bit.

The references are ``sensors.count_pairs``, ``detect_pairs`` and ``place`` (every pair's
differences and squared distance, the masks, the field-of-view test, the detection draws, the
noise h(dp) and the payloads, as array code) and ``intake.apply_setpoints`` / ``apply_commands``.
Random scenes include targets on a sensor, exactly at range, on the edge of the field of view,
inactive sensors, invisible targets and forbidden pairs. Equality is exact, and ``sense`` must
leave the random stream where the references leave it (the next draw of the world depends on it).
Random rows of setpoints and commands include bad frames, masks, NaN and infinities and one
vehicle more than once.
"""

import copy

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from sim_vehicles import intake
from sim_vehicles.intake import (
    CommandRows,
    CommandRule,
    CommandTargets,
    SetpointRows,
    Setpoints,
    apply_commands,
    apply_setpoints,
)
from sim_vehicles.params import WorldParams
from sim_vehicles.sensors import (
    Boresight,
    SensorSetup,
    SensorState,
    SensorTable,
    count_pairs,
    detect_pairs,
    place,
    sense,
)
from tests.sim_vehicles.references import kernels, same


@st.composite
def scenes(draw):
    n_allies = draw(st.integers(0, 6))
    n_gr = draw(st.integers(0, 3))
    n_enemies = draw(st.integers(0, 8))
    p = WorldParams(p_gr_m=tuple((0.0, 0.0) for _ in range(n_gr)))
    table = SensorTable.build(p, n_allies)
    n_s, n_t = len(table), n_allies + n_enemies
    seed = draw(st.integers(0, 2**32 - 1))
    g = np.random.default_rng(seed)
    scale = draw(st.sampled_from([50.0, 500.0, 3000.0]))
    sensor_pos = g.uniform(-scale, scale, (n_s, 2))
    target_pos = g.uniform(-scale, scale, (n_t, 2))
    heading = g.uniform(-4.0, 4.0, n_s)
    if n_s and n_t:
        # degenerate geometry: a target on a sensor, one exactly at range, one on the boresight
        # edge of the field of view
        target_pos[0] = sensor_pos[g.integers(n_s)]
        s = g.integers(n_s)
        target_pos[-1] = sensor_pos[s] + np.array([table.range_m[s], 0.0])
        s = g.integers(n_s)
        a = heading[s] + table.half_fov_rad[s]
        target_pos[n_t // 2] = sensor_pos[s] + 0.5 * table.range_m[s] * np.array([np.cos(a), np.sin(a)])
    active = g.random(n_s) < draw(st.sampled_from([0.0, 0.7, 1.0]))
    visible = g.random(n_t) < draw(st.sampled_from([0.5, 1.0]))
    allowed = g.random((n_s, n_t)) < draw(st.sampled_from([0.3, 1.0]))
    target_payload = np.concatenate((np.full(n_allies, -1), g.integers(0, 4, n_enemies)))
    scene = SensorState(sensor_pos, heading, active, target_pos, visible)
    return p, table, SensorSetup.of(table, p, allowed, target_payload, n_allies), scene, seed


@settings(max_examples=150, deadline=None)
@given(scenes())
def test_compiled_sensing_equals_the_references(scene):
    p, table, setup, scene, seed = scene
    coverage, readout = setup
    n = count_pairs.compiled()(scene, coverage)
    same(n, count_pairs.reference(scene, coverage), "count_pairs")
    g = np.random.default_rng(seed)
    boresight = Boresight(np.cos(scene.sensor_heading_rad), np.sin(scene.sensor_heading_rad))
    draws = g.random(n)
    pairs = detect_pairs.compiled()(scene, boresight, coverage, draws)
    same(pairs, detect_pairs.reference(scene, boresight, coverage, draws), "detect_pairs")
    draws = g.random((pairs.sensor.shape[0], 2))
    got = place.compiled()(scene.target_pos_m, pairs, readout, draws)
    same(got, place.reference(scene.target_pos_m, pairs, readout, draws), "place")

    r1, r2 = np.random.default_rng(seed + 1), np.random.default_rng(seed + 1)
    with kernels(True):
        det = sense(r1, p, table, setup, 0.0, scene)
    with kernels(False):
        ref = sense(r2, p, table, setup, 0.0, scene)
    for name in ("det_sensor", "det_pos_m", "det_payload", "truth_kind", "truth_index"):
        same(getattr(det, name), getattr(ref, name), name)
    assert r1.random() == r2.random()  # the same number of draws


def _values(g: np.random.Generator, n: int) -> np.ndarray:
    v = g.normal(size=n) * 5.0
    pick = g.random(n) < 0.2
    v[pick] = g.choice([np.nan, np.inf, -np.inf, 1e300, -0.0], size=int(pick.sum()))
    return v


@settings(max_examples=150, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 6), rows=st.integers(0, 20))
def test_compiled_setpoints_equal_the_reference(seed, n, rows):
    g = np.random.default_rng(seed)
    i64 = np.int64
    batch = SetpointRows(
        vehicle=g.integers(0, n, rows),
        time_boot_ms=g.integers(0, 10**6, rows),
        frame=g.choice(np.array([1, 1, 1, 8], dtype=i64), rows),
        type_mask=g.choice(np.array([0, 8, 16, 24, 2048, 3527, 0xDC7], dtype=i64), rows),
        vx_m_s=_values(g, rows),
        vy_m_s=_values(g, rows),
        yaw_rate_rad_s=_values(g, rows),
    )
    state = Setpoints(
        stamp_ms=np.full(n, -1, dtype=i64),
        mode=g.choice(np.array([4, 4, 5], dtype=i64), n),
        vn_m_s=g.normal(size=n),
        ve_m_s=g.normal(size=n),
        yaw_rate_rad_s=g.normal(size=n),
        time_s=np.full(n, -np.inf),
    )
    mine = copy.deepcopy(state)
    out = apply_setpoints.compiled()(batch, state, 4, 12.5)
    same(out, apply_setpoints.reference(batch, mine, 4, 12.5), "codes")
    same(state, mine, "setpoints")
    assert set(out.tolist()) <= {intake.TAKEN, intake.UNSUPPORTED, intake.NOT_FINITE}


@settings(max_examples=150, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 6), rows=st.integers(0, 20), flags=st.booleans())
def test_compiled_commands_equal_the_reference(seed, n, rows, flags):
    """An ally's command (flags, no clipping) and a ground radar's rate (no flags, clipped to [-1, 1])."""
    g = np.random.default_rng(seed)
    batch = CommandRows(
        vehicle=g.integers(0, n, rows),
        tick=g.integers(0, 100, rows),
        value=_values(g, rows),
        flags=g.integers(0, 64, rows) if flags else np.zeros(0, dtype=np.int64),
    )
    if flags:
        targets = CommandTargets(
            np.full(n, -1, dtype=np.int64), np.zeros(n), np.ones(n, dtype=bool), np.zeros(n, dtype=np.uint8)
        )
        rule = CommandRule(1, 30, -np.inf, np.inf)
    else:
        targets = CommandTargets(
            np.full(n, -1, dtype=np.int64), np.ones(n), np.zeros(0, dtype=bool), np.zeros(0, dtype=np.uint8)
        )
        rule = CommandRule(0, 0, -1.0, 1.0)
    mine = copy.deepcopy(targets)
    out = apply_commands.compiled()(batch, targets, rule)
    same(out, apply_commands.reference(batch, mine, rule), "codes")
    same(targets, mine, "targets")
