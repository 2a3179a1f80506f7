"""The compiled sensing (``sim_vehicles.kernels``) against the array code it replaced, bit for bit.

``sense_arrays`` is the numpy formulation of ``sensors.sense`` before the kernels (kept here as
the reference): every pair's differences and squared distance, the masks, the field-of-view
test, the detection draws, the noise h(dp) and the payloads. Random scenes include targets on a
sensor, exactly at range, on the edge of the field of view, inactive sensors, invisible targets
and forbidden pairs. Equality is exact, and the random stream must be left where the array code
leaves it (the next draw of the world depends on it).
"""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from sim_vehicles.params import WorldParams
from sim_vehicles.sensors import EO, NO_PAYLOAD, TRUTH_ALLY, TRUTH_ENEMY, SensorTable, noise, sense


def sense_arrays(rng, params, table, sensor_pos_m, sensor_heading_rad, sensor_active, target_pos_m,
                 target_visible, pair_allowed, target_payload, n_allies):
    n_t = target_pos_m.shape[0]
    dx = target_pos_m[None, :, 0] - sensor_pos_m[:, 0, None]
    dy = target_pos_m[None, :, 1] - sensor_pos_m[:, 1, None]
    d2 = dx * dx + dy * dy
    mask = d2 <= table.range2_m2[:, None]
    mask &= pair_allowed
    mask &= sensor_active[:, None]
    mask &= target_visible[None, :]
    idx = np.flatnonzero(mask)
    si, ti = np.divmod(idx, n_t)
    dp = np.stack((dx.ravel()[idx], dy.ravel()[idx]), axis=1)
    dist = np.sqrt(d2.ravel()[idx])
    along = dp[:, 0] * np.cos(sensor_heading_rad)[si] + dp[:, 1] * np.sin(sensor_heading_rad)[si]
    keep = along >= dist * table.cos_half_fov[si]
    keep &= rng.random(si.shape[0]) < table.prob[si]
    si, ti, dp, dist = si[keep], ti[keep], dp[keep], dist[keep]
    u = rng.random((si.shape[0], 2))
    pos = target_pos_m[ti] + noise(dp, np.maximum(dist, 1e-9), u, params)
    is_enemy = ti >= n_allies
    payload = np.full(si.shape[0], NO_PAYLOAD, dtype=np.int64)
    ident = is_enemy & (table.kind[si] == EO) & (dist <= params.r_eo_payload_m)
    payload[ident] = target_payload[ti[ident]]
    return si, pos, payload, np.where(is_enemy, TRUTH_ENEMY, TRUTH_ALLY), np.where(is_enemy, ti - n_allies, ti)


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
    return p, table, sensor_pos, heading, active, target_pos, visible, allowed, target_payload, n_allies, seed


@settings(max_examples=150, deadline=None)
@given(scenes())
def test_compiled_sensing_equals_the_array_code(scene):
    p, table, sensor_pos, heading, active, target_pos, visible, allowed, target_payload, n_allies, seed = scene
    r1, r2 = np.random.default_rng(seed + 1), np.random.default_rng(seed + 1)
    det = sense(r1, p, table, 0.0, sensor_pos, heading, active, target_pos, visible, allowed, target_payload, n_allies)
    ref = sense_arrays(r2, p, table, sensor_pos, heading, active, target_pos, visible, allowed, target_payload, n_allies)
    got = (det.det_sensor, det.det_pos_m, det.det_payload, det.truth_kind, det.truth_index)
    for a, b in zip(got, ref):
        assert a.shape == b.shape
        assert np.array_equal(a, b)
        assert a.dtype.kind == b.dtype.kind
    assert r1.random() == r2.random()  # the same number of draws
