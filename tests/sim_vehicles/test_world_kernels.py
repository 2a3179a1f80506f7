"""The compiled tick of the world (``sim_vehicles.kernels``: ``track_distances``, ``reward``,
``move_allies``, ``move_enemies``, ``attacker``, ``sensor_state``, and the one-pass path of
``World.step`` through ``step_actions`` and ``step_motion`` when no ally is out of its GCS's range)
against the array code it replaced, bit for bit.

``step_arrays`` is ``World.step`` as numpy code before the kernels (kept here as the
reference), and ``attacker.enemy_velocity`` is the attacker's formula the ``attacker`` kernel
reproduces. Random trials are played both ways from the same state with actions that fire every
effector, send allies out of their GCS's range, carry NaN and infinities, and with the red
link's enemy commands (too fast, NaN, infinite) as well as the attacker's own. Every array of the
state, every field of the step's result and the random stream must be the same.
"""

import copy
from unittest import mock

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim_vehicles.attacker import enemy_velocity
from sim_vehicles.geometry import norm2d, wrap_angle
from sim_vehicles.kernels import _pairwise_sum
from sim_vehicles.scenario import load_scenario
from sim_vehicles.sensors import TRUTH_ENEMY, sense
from sim_vehicles.world import AllyActions, StepResult, World


def step_arrays(w: World, actions: AllyActions, enemy_vel_m_s=None) -> StepResult:
    n, ne = w.n_allies, w.n_enemies
    if not w.alive:
        empty = np.zeros(0, dtype=np.int64)
        return StepResult(0.0, np.zeros(n), empty, empty, empty, True, False, w.outcome)
    p = w.params
    act = actions.sanitized()
    a, e = w.allies, w.enemies
    if enemy_vel_m_s is None:
        enemy_cmd = enemy_velocity(e, w.tick, a.pos_m, a.functional, w.scenario.enemies, p)
    else:
        enemy_cmd = enemy_vel_m_s
    w._recall(act)  # array code in the world too: allies out of their GCS's range fly back
    f_a = a.functional
    act.emp &= f_a
    dx = a.pos_m[:, 0, None] - e.pos_m[None, :, 0]
    dy = a.pos_m[:, 1, None] - e.pos_m[None, :, 1]
    d1 = np.abs(dx) + np.abs(dy)
    weight = (f_a[:, None] & e.functional[None, :]) * e.payload[None, :]
    effective = (act.emp[:, None] | (act.spoof[:, None] & ~e.spoof_immune[None, :])
                 | ((act.jam | act.hack)[:, None] & e.gcs_controlled[None, :]))  # u^{i,j}_t
    u_ij = effective & f_a[:, None]
    in_range = np.hypot(dx, dy) <= p.r_n_m
    r_track = -(weight * np.tanh(d1 / p.tanh_scale_m)).sum(axis=1)
    r_track -= f_a * np.tanh(np.abs(act.move_angle_rad) + np.abs(act.speed_ratio))
    r_neut = (weight * (u_ij & in_range)).sum(axis=1)
    ally_rewards = r_track + r_neut
    hit = (u_ij & in_range).any(axis=0) & e.functional
    out_of_link = e.gcs_controlled & e.functional & (norm2d(e.pos_m - np.nan_to_num(e.gcs_pos_m)) > p.r_egcs_m)
    e.functional = e.functional & ~hit & ~out_of_link
    fired = np.flatnonzero(act.emp)
    survive = w.rng.random(fired.size) >= p.pr_empd
    destroyed = fired[~survive]
    a.emp_used = a.emp_used | act.emp
    a.functional = a.functional.copy()
    a.functional[destroyed] = False
    speed = p.v_sr_max_m_s * act.speed_ratio * f_a
    a.vel_m_s = np.stack((np.cos(act.move_angle_rad), np.sin(act.move_angle_rad)), axis=1) * speed[:, None]
    a.pos_m = a.pos_m + a.vel_m_s * p.dt_s
    a.heading_rad = wrap_angle(a.heading_rad + p.v_as_max_rad_s * act.heading_rate * p.dt_s * f_a)
    a.eo_rad = np.clip(a.eo_rad + p.v_eo_max_rad_s * act.eo_rate * p.dt_s * f_a, -p.eo_max_rad, p.eo_max_rad)
    a.radar_on = act.radar_on.copy()
    if enemy_vel_m_s is None:
        vel = enemy_cmd
    else:
        vel = np.array(enemy_cmd, dtype=float).reshape(ne, 2)
        vel[vel != vel] = 0.0
        norm = norm2d(vel)
        vel *= (np.minimum(norm, e.speed_m_s) / np.maximum(norm, 1e-12))[:, None]
    vel[~(e.functional & (e.launch_tick <= w.tick))] = 0.0
    e.vel_m_s = vel
    e.pos_m = e.pos_m + e.vel_m_s * p.dt_s
    w.gr_heading_rad = wrap_angle(w.gr_heading_rad + p.v_gr_max_rad_s * act.gr_rate * p.dt_s)
    w.tick += 1
    a.gcs_controlled = norm2d(a.pos_m - a.gcs_pos_m) <= p.r_gc_m
    in_ra = e.functional & (norm2d(e.pos_m - np.asarray(p.p_ra_m, dtype=float)) <= p.r_ra_m)
    w._sense = lambda: sense_arrays(w)  # the array code of the sensors' inputs
    terminated, truncated = w._end_tick(bool(in_ra.any()))  # the world's own (array code, not compiled)
    return StepResult(float(ally_rewards.sum()), ally_rewards, np.flatnonzero(hit), np.flatnonzero(out_of_link),
                      destroyed, terminated, truncated, w.outcome)


def sense_arrays(w: World):
    """``World._sense`` as numpy code before ``kernels.sensor_state``."""
    a, e = w.allies, w.enemies
    owner_pos = np.repeat(a.pos_m, 3, axis=0)
    heading = np.repeat(a.heading_rad, 3)
    heading[1::3] += a.eo_rad  # EO rows: heading + EO angle
    sensor_pos = np.concatenate((w._gr_pos, owner_pos))
    sensor_heading = np.concatenate((w.gr_heading_rad, wrap_angle(heading)))
    active = np.ones(len(w.sensors), dtype=bool)
    drone_active = np.repeat(a.functional, 3)
    drone_active[0::3] &= a.radar_on
    active[w.n_gr:] = drone_active
    flying = e.functional & (e.launch_tick <= w.tick)
    return sense(w.rng, w.params, w.sensors, w.t_s, sensor_pos, sensor_heading, active,
                 np.concatenate((a.pos_m, e.pos_m)), np.concatenate((a.functional, flying)), w._pair_allowed,
                 w._target_payload, w.n_allies)


def _same(x, y, what):
    x, y = np.asarray(x), np.asarray(y)
    assert x.shape == y.shape, what
    assert x.dtype.kind == y.dtype.kind, what
    assert np.array_equal(x, y, equal_nan=True), what
    if x.dtype.kind == "f":
        assert np.array_equal(np.signbit(x), np.signbit(y)), what  # -0.0 is not 0.0


def _same_world(w1: World, w2: World) -> None:
    for part in ("allies", "enemies"):
        for name, v in vars(getattr(w1, part)).items():
            _same(v, getattr(getattr(w2, part), name), f"{part}.{name}")
    _same(w1.gr_heading_rad, w2.gr_heading_rad, "gr_heading_rad")
    assert (w1.tick, w1.alive, w1.outcome) == (w2.tick, w2.alive, w2.outcome)
    for name, v in vars(w1.detections).items():
        if isinstance(v, np.ndarray):
            _same(v, getattr(w2.detections, name), f"detections.{name}")
    assert w1.rng.random() == w2.rng.random()  # the same number of draws


def _actions(g: np.random.Generator, w: World, chase: bool) -> AllyActions:
    n = w.n_allies
    a = AllyActions.hold(n, max(w.n_gr, 1))
    a.speed_ratio[:] = g.uniform(-0.2, 1.2, n)
    a.move_angle_rad[:] = g.uniform(-7.0, 7.0, n)
    if chase and w.enemies.functional.any():  # toward the nearest enemy, so that effectors hit
        pos = w.enemies.pos_m[w.enemies.functional]
        d = pos[None, :, :] - w.allies.pos_m[:, None, :]
        j = np.argmin(np.hypot(d[..., 0], d[..., 1]), axis=1)
        v = d[np.arange(n), j]
        a.move_angle_rad[:] = np.arctan2(v[:, 1], v[:, 0])
        a.speed_ratio[:] = np.minimum(1.0, np.hypot(v[:, 0], v[:, 1]) / 20.0)
    a.heading_rate[:] = g.uniform(-1.5, 1.5, n)
    a.eo_rate[:] = g.uniform(-1.5, 1.5, n)
    a.radar_on[:] = g.random(n) < 0.7
    a.gr_rate[:] = g.uniform(-1.3, 1.3, a.gr_rate.shape[0])
    for name, prob in (("emp", 0.05), ("jam", 0.2), ("spoof", 0.2), ("hack", 0.2)):
        getattr(a, name)[:] = g.random(n) < prob
    for name, bad in (("speed_ratio", np.nan), ("move_angle_rad", np.inf), ("eo_rate", np.nan),
                      ("heading_rate", -np.inf)):
        if g.random() < 0.1:
            getattr(a, name)[g.integers(n)] = bad
    return a


@pytest.mark.parametrize("scenario", ["default", "decoy", "overloaded"])
@settings(max_examples=12, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), red_link=st.booleans(), far=st.booleans())
def test_compiled_step_equals_the_array_code(scenario, seed, red_link, far):
    w1 = World(load_scenario(scenario), seed=seed % 1000)
    g = np.random.default_rng(seed)
    if far:  # some allies out of their GCS's range: they fly back, with no effector
        pos = w1.allies.pos_m.copy()
        pos[g.random(w1.n_allies) < 0.5] += 5e3
        w1.allies.pos_m = pos
        w1._update_control()
    w2 = copy.deepcopy(w1)
    with mock.patch.object(World, "_step_one_pass", autospec=True, side_effect=World._step_one_pass) as spy:
        for t in range(40 if scenario != "overloaded" else 12):
            act = _actions(g, w1, chase=g.random() < 0.7)
            ev = None
            if red_link:
                ev = enemy_velocity(w1.enemies, w1.tick, w1.allies.pos_m, w1.allies.functional, w1.scenario.enemies,
                                    w1.params) * g.choice([1.0, 3.0])
                if g.random() < 0.2:
                    ev[g.integers(ev.shape[0]), g.integers(2)] = g.choice([np.nan, np.inf, 1e300])
            r1 = w1.step(act, None if ev is None else ev.copy())
            with np.errstate(invalid="ignore"):  # the array code's inf - inf and inf * 0 (NaN, as the kernels give)
                r2 = step_arrays(w2, act, None if ev is None else ev.copy())
            for name in ("reward", "ally_rewards", "neutralized", "lost_link", "emp_destroyed"):
                _same(getattr(r1, name), getattr(r2, name), name)
            assert (r1.terminated, r1.truncated, r1.outcome) == (r2.terminated, r2.truncated, r2.outcome)
            _same_world(w1, w2)
    assert spy.call_count > 0 or far  # World.step's one-pass path was taken (and, allies far, the recall's)


@settings(max_examples=200, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(0, 12), ne=st.integers(0, 12), spread=st.sampled_from([1.0, 50.0, 600.0]))
def test_compiled_attacker_equals_enemy_velocity(seed, n, ne, spread):
    """Random enemies (threats and decoys, launched or not, dead or alive) around the area and
    random allies: the kernel gives ``enemy_velocity``'s command bit for bit."""
    from sim_vehicles.attacker import ROLE_DECOY, EnemyState
    from sim_vehicles.kernels import attacker

    g = np.random.default_rng(seed)
    sc = load_scenario("decoy")
    p, spec = sc.params, sc.enemies
    p_ra = np.asarray(p.p_ra_m, dtype=float)
    e = EnemyState(
        pos_m=p_ra + g.normal(size=(ne, 2)) * spread * g.choice([1.0, 10.0]), payload=np.ones(ne, dtype=np.int64),
        gcs_controlled=g.random(ne) < 0.5, gcs_pos_m=np.zeros((ne, 2)), functional=g.random(ne) < 0.8,
        speed_m_s=g.uniform(0.0, 8.0, ne), launch_tick=g.integers(0, 4, ne), role=g.integers(0, 2, ne),
        spoof_immune=np.zeros(ne, dtype=bool), vel_m_s=np.zeros((ne, 2)), gcs_sites_m=np.zeros((1, 2)))
    if ne and g.random() < 0.3:
        e.pos_m[0] = p_ra  # on the area's centre: the 1e-9 guards
    ally_pos = p_ra + g.normal(size=(n, 2)) * spread
    f_a = g.random(n) < 0.7
    if n and ne and g.random() < 0.3:
        ally_pos[0] = e.pos_m[-1]  # an ally on a decoy
    if n > 1 and ne and g.random() < 0.5:  # two nearest allies, 5 m away: the first one counts, as for np.argmin
        e.pos_m[0] = np.round(e.pos_m[0])
        e.role[0], e.functional[0], e.launch_tick[0] = ROLE_DECOY, True, 0
        ally_pos[0], ally_pos[1] = e.pos_m[0] + (3.0, 4.0), e.pos_m[0] + (-4.0, 3.0)
        f_a[:2] = True
    tick = int(g.integers(0, 4))
    ref = enemy_velocity(e, tick, ally_pos, f_a, spec, p)
    got = attacker(e.pos_m, e.speed_m_s, e.role, e.functional, e.launch_tick, tick, ally_pos, f_a, p_ra, p.dt_s,
                   ROLE_DECOY, spec.decoy.standoff_m, spec.decoy.evade_range_m)
    _same(got, ref, "command")


@pytest.mark.parametrize("red_link", [False, True])
def test_boundaries_are_those_of_the_array_code(red_link):
    """Exactly at r_N from an ally firing, exactly at r_RA from the area's centre (a grounded
    enemy, so that it stays there): inside, for the kernels as for the array code."""
    w1 = next(w for w in (World(load_scenario("default"), seed=s) for s in range(100)) if w.n_enemies >= 2)
    p = w1.params
    e = copy.deepcopy(w1.enemies)
    p_ra = np.asarray(p.p_ra_m, dtype=float)
    e.pos_m[0] = p_ra + (p.r_ra_m, 0.0)
    e.launch_tick[0] = 10**6
    e.pos_m[1] = w1.allies.pos_m[0] + (0.0, p.r_n_m)
    e.launch_tick[1] = 10**6
    e.gcs_controlled[1] = True
    w1.set_state(enemies=e)
    w2 = copy.deepcopy(w1)
    act = AllyActions.hold(w1.n_allies, max(w1.n_gr, 1))
    act.jam[0] = True
    ev = np.zeros((w1.n_enemies, 2)) if red_link else None
    r1, r2 = w1.step(act, ev), step_arrays(w2, act, ev)
    assert list(r1.neutralized) == list(r2.neutralized) == [1]
    assert r1.outcome == r2.outcome == "defeat"
    _same(r1.ally_rewards, r2.ally_rewards, "ally_rewards")
    _same_world(w1, w2)


def test_link_loss_and_a_launch_at_the_next_tick_are_those_of_the_array_code():
    """An enemy that leaves its GCS's range this tick (lost with its link, so not moved) and
    one that launches at the next tick (seen by the sensors of x_{t+1}): the one-pass step of
    the world as the array code."""
    w1 = next(w for w in (World(load_scenario("default"), seed=s) for s in range(100)) if w.n_enemies >= 3)
    e = copy.deepcopy(w1.enemies)
    e.gcs_controlled[0] = True
    e.gcs_pos_m[0] = e.pos_m[0] + (w1.params.r_egcs_m + 1.0, 0.0)
    e.launch_tick[1] = w1.tick + 1
    e.pos_m[1] = w1.allies.pos_m[0] + (50.0, 0.0)  # within the ally's sensors' reach
    w1.set_state(enemies=e)
    w2 = copy.deepcopy(w1)
    act = AllyActions.hold(w1.n_allies, max(w1.n_gr, 1))
    with mock.patch.object(World, "_step_one_pass", autospec=True, side_effect=World._step_one_pass) as spy:
        r1 = w1.step(act)
    r2 = step_arrays(w2, act)
    assert spy.call_count == 1 and list(r1.lost_link) == list(r2.lost_link) == [0]
    det = w1.detections
    assert not w1.enemies.functional[0] and ((det.truth_kind == TRUTH_ENEMY) & (det.truth_index == 1)).any()
    _same(r1.ally_rewards, r2.ally_rewards, "ally_rewards")
    _same_world(w1, w2)


@pytest.mark.parametrize("n", [0, 1, 7, 8, 9, 100, 127, 128, 129, 136, 255, 256, 257, 1000, 3001])
def test_pairwise_sum_is_numpys(n):
    """The reward's row sums are numpy's: the same pairwise tree, the same bits."""
    from numba import njit

    @njit
    def row_sums(m):
        out = np.empty(m.shape[0])
        for i in range(m.shape[0]):
            out[i] = 0.0 + _pairwise_sum(m[i], 0, m.shape[1])
        return out

    g = np.random.default_rng(n)
    m = g.normal(size=(4, n)) * g.uniform(0.01, 1e3, size=(4, n))
    if n > 1:
        m[0, 1] = -0.0
    _same(row_sums(m), m.sum(axis=1), f"sums of {n}")


def sanitized_arrays(act: AllyActions) -> AllyActions:
    """``AllyActions.sanitized`` as numpy code (the reference)."""
    rates = np.array((act.speed_ratio, act.heading_rate, act.eo_rate), dtype=float)
    np.clip(rates, -1.0, 1.0, out=rates)
    rates[rates != rates] = 0.0
    np.maximum(rates[0], 0.0, out=rates[0])
    angle = wrap_angle(act.move_angle_rad)
    angle[angle != angle] = 0.0
    flags = np.array((act.radar_on, act.emp, act.jam, act.spoof, act.hack), dtype=float) > 0.5
    gr = np.clip(np.asarray(act.gr_rate, dtype=float), -1.0, 1.0)
    gr[gr != gr] = 0.0
    return AllyActions(speed_ratio=rates[0], move_angle_rad=angle, heading_rate=rates[1], eo_rate=rates[2],
                       radar_on=flags[0], emp=flags[1], jam=flags[2], spoof=flags[3], hack=flags[4], gr_rate=gr)


SPECIAL = [0.0, -0.0, 1.0, -1.0, 0.5, 1e300, -1e300, np.inf, -np.inf, np.nan, 1e-310, np.pi, -np.pi, 3 * np.pi]


@settings(max_examples=200, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(0, 30), n_gr=st.integers(0, 3), flags=st.sampled_from(["bool", "float", "int"]))
def test_compiled_sanitize_equals_the_array_code(seed, n, n_gr, flags):
    g = np.random.default_rng(seed)

    def values(k, scale):
        v = g.normal(size=k) * scale
        pick = g.random(k) < 0.3
        v[pick] = g.choice(SPECIAL, size=int(pick.sum()))
        return v

    def flag():
        return {"bool": g.random(n) < 0.5, "float": values(n, 1.0), "int": g.integers(-1, 3, n)}[flags]

    with np.errstate(invalid="ignore"):
        act = AllyActions(speed_ratio=values(n, 1.0), move_angle_rad=values(n, 5.0), heading_rate=values(n, 1.0),
                          eo_rate=values(n, 1.0), radar_on=flag(), emp=flag(), jam=flag(), spoof=flag(), hack=flag(),
                          gr_rate=values(n_gr, 1.0))
        got, ref = act.sanitized(), sanitized_arrays(act)
    for name, v in vars(ref).items():
        _same(getattr(got, name), v, name)


def test_sanitize_refuses_arrays_of_different_lengths():
    act = AllyActions.hold(3)
    act.emp = np.zeros(2, dtype=bool)
    with pytest.raises(ValueError, match="differ in shape"):
        act.sanitized()
