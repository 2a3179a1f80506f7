"""The world's compiled tick (``sim_vehicles.kernels``) against its readable references, bit for bit.

Every kernel's reference is the array code in the module that owns the model (``motion``,
``reward``, ``onepass``, ``sensors``, ``attacker``); ``CUAS_KERNELS=0`` runs them. Random trials are
played both ways from the same state with actions that fire every effector, send allies out of
their GCS's range, carry NaN and infinities, and with the red link's enemy commands (too fast,
NaN, infinite) as well as the attacker's own: every array of the state, every field of the step's
result and the random stream must be the same. Each kernel call of such trials is also replayed
on its reference (``Kernel.compiled()`` against ``Kernel.reference``), the one-pass step is held to
the general one, and a trial run in a process with ``CUAS_KERNELS=0`` to one run without.
"""

import copy
import dataclasses
import hashlib
import os
import subprocess
import sys
from unittest import mock

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim_vehicles.attacker import ROLE_DECOY, AttackPlan, attacker
from sim_vehicles.kernels import _pairwise_sum
from sim_vehicles.motion import sanitize
from sim_vehicles.scenario import load_scenario
from sim_vehicles.sensors import TRUTH_ENEMY
from sim_vehicles.state import Actions, Allies, Enemies
from sim_vehicles.world import AllyActions, World
from tests.sim_vehicles.references import KERNELS, kernels, same


def test_every_kernel_of_the_world_is_here():
    names = sorted(k.target.partition(":")[2] for k in KERNELS)
    assert names == sorted(
        [
            "sanitize",
            "move_allies",
            "move_enemies",
            "track_distances",
            "reward",
            "step_actions",
            "step_motion",
            "sensor_state",
            "count_pairs",
            "detect_pairs",
            "place",
            "attacker",
            "apply_setpoints",
            "apply_commands",
        ]
    )
    assert all(k.compiled() is not k.reference for k in KERNELS)


def test_a_kernel_file_refuses_fields_it_was_not_written_for():
    """numba's cache keys on a loop's own file: a NamedTuple whose fields changed elsewhere must not
    run the loops compiled for the old ones."""
    from typing import NamedTuple

    from sim_vehicles.kernels import autopilots, layout, pairs, tick

    for module in (tick, pairs, autopilots):
        layout.check(module.__name__, module.TYPES, module.LAYOUT)  # as at import

    class Allies(NamedTuple):  # the state's Allies with two fields swapped
        heading_rad: np.ndarray
        pos_m: np.ndarray

    with pytest.raises(ImportError, match="fields of its NamedTuples changed"):
        layout.check("tick", (Allies,) + tick.TYPES[1:], tick.LAYOUT)


def _same_world(w1: World, w2: World) -> None:
    for part in ("allies", "enemies"):
        for name, v in vars(getattr(w1, part)).items():
            same(v, getattr(getattr(w2, part), name), f"{part}.{name}")
    same(w1.gr_heading_rad, w2.gr_heading_rad, "gr_heading_rad")
    assert (w1.tick, w1.alive, w1.outcome) == (w2.tick, w2.alive, w2.outcome)
    for name, v in vars(w1.detections).items():
        if isinstance(v, np.ndarray):
            same(v, getattr(w2.detections, name), f"detections.{name}")
    assert w1.rng.random() == w2.rng.random()  # the same number of draws


def _same_result(r1, r2) -> None:
    for name in ("reward", "ally_rewards", "neutralized", "lost_link", "emp_destroyed"):
        same(getattr(r1, name), getattr(r2, name), name)
    assert (r1.terminated, r1.truncated, r1.outcome) == (r2.terminated, r2.truncated, r2.outcome)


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
    for name, bad in (
        ("speed_ratio", np.nan),
        ("move_angle_rad", np.inf),
        ("eo_rate", np.nan),
        ("heading_rate", -np.inf),
    ):
        if g.random() < 0.1:
            getattr(a, name)[g.integers(n)] = bad
    return a


def _enemy_command(g: np.random.Generator, w: World) -> np.ndarray:
    """The attacker's command as the red link could bring it: sometimes too fast, NaN or infinite."""
    ev = w.attacker_command() * g.choice([1.0, 3.0])
    if g.random() < 0.2:
        ev[g.integers(ev.shape[0]), g.integers(2)] = g.choice([np.nan, np.inf, 1e300])
    return ev


def _scenario(name: str):
    """A shipped scenario, or ``weaving``: the study's ``contested`` with manoeuvring threats."""
    if name == "weaving":
        sc = load_scenario("contested")
        return dataclasses.replace(sc, enemies=dataclasses.replace(sc.enemies, weave_rad=0.7, weave_period_s=20.0))
    return load_scenario(name)


def _world(scenario: str, seed: int, far: bool) -> World:
    w = World(_scenario(scenario), seed=seed % 1000)
    if far:  # some allies out of their GCS's range: they fly back, with no effector
        g = np.random.default_rng(seed)
        pos = w.allies.pos_m.copy()
        pos[g.random(w.n_allies) < 0.5] += 5e3
        w.allies.pos_m = pos
        w._update_control()
    return w


def _play_both(w1: World, w2: World, g: np.random.Generator, ticks: int, red_link: bool, step2=None) -> None:
    """The same actions on both worlds, tick by tick (``step2`` steps the second one)."""
    for _ in range(ticks):
        act = _actions(g, w1, chase=g.random() < 0.7)
        ev = _enemy_command(g, w1) if red_link else None
        with kernels(True):
            r1 = w1.step(act, None if ev is None else ev.copy())
        r2 = (step2 or w2.step)(act, None if ev is None else ev.copy())
        _same_result(r1, r2)
        _same_world(w1, w2)


@pytest.mark.parametrize("scenario", ["default", "decoy", "overloaded", "weaving", "decoy-family"])
@settings(max_examples=12, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), red_link=st.booleans(), far=st.booleans())
def test_compiled_step_equals_the_references(scenario, seed, red_link, far):
    w1 = _world(scenario, seed, far)
    w2 = copy.deepcopy(w1)

    def step_references(act, ev):
        with kernels(False):
            return w2.step(act, ev)

    with mock.patch.object(World, "_step_one_pass", autospec=True, side_effect=World._step_one_pass) as spy:
        _play_both(
            w1, w2, np.random.default_rng(seed), 40 if scenario != "overloaded" else 12, red_link, step_references
        )
    assert spy.call_count > 0 or far  # World.step's one-pass path was taken (and, allies far, the recall's)


@pytest.mark.parametrize("scenario", ["default", "decoy", "weaving", "decoy-family"])
@settings(max_examples=8, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), red_link=st.booleans())
def test_one_pass_step_is_the_general_step(scenario, seed, red_link):
    """With every ally within its GCS's range, the two kernels of the one-pass step give what the
    general step (sanitize, reward, move_allies, move_enemies, sensor_state) gives."""
    w1 = _world(scenario, seed, far=False)
    w2 = copy.deepcopy(w1)
    w2._one_pass_actions = lambda actions: None

    def step_general(act, ev):
        with kernels(True):
            return w2.step(act, ev)

    _play_both(w1, w2, np.random.default_rng(seed), 40, red_link, step_general)


@pytest.mark.parametrize("scenario", ["default", "decoy", "overloaded", "weaving", "decoy-family"])
@pytest.mark.parametrize("far", [False, True])
def test_each_kernel_call_of_a_trial_equals_its_reference(scenario, far):
    """Every kernel call of random trials, compiled, replayed on the kernel's reference: the same
    result and the same changes to its arguments (``move_enemies`` holds the command in place)."""
    calls = []

    def recording(k, fn):
        def call(*args):
            before = copy.deepcopy(args)
            out = fn(*args)
            calls.append((k, before, copy.deepcopy(args), copy.deepcopy(out)))
            return out

        return call

    for seed, red_link in ((1, False), (2, True)):
        g = np.random.default_rng(seed)
        with kernels(True):
            for k in KERNELS:
                k._fn = recording(k, k.compiled())
            w = _world(scenario, seed, far)  # its first scene too
            for _ in range(25 if scenario != "overloaded" else 6):
                w.step(_actions(g, w, chase=g.random() < 0.7), _enemy_command(g, w) if red_link else None)
    seen = {k.target for k, *_ in calls}
    assert {
        "sim_vehicles.kernels:attacker",
        "sim_vehicles.kernels:sensor_state",
        "sim_vehicles.kernels:count_pairs",
        "sim_vehicles.kernels:detect_pairs",
        "sim_vehicles.kernels:place",
    } <= seen
    general = {
        "sim_vehicles.kernels:" + n for n in ("sanitize", "reward", "move_allies", "move_enemies", "track_distances")
    }
    assert (general <= seen) if far else ("sim_vehicles.kernels:step_motion" in seen)
    for k, before, after, out in calls:
        args = copy.deepcopy(before)
        with np.errstate(invalid="ignore"):
            ref = k.reference(*args)
        same(out, ref, k.target)
        same(after, args, f"{k.target} arguments")


@settings(max_examples=200, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(0, 12),
    ne=st.integers(0, 12),
    spread=st.sampled_from([1.0, 50.0, 600.0]),
)
def test_compiled_attacker_equals_its_reference(seed, n, ne, spread):
    """Random enemies (threats and decoys, launched or not, dead or alive) around the area and
    random allies: the kernel gives the reference's command bit for bit."""
    g = np.random.default_rng(seed)
    sc = load_scenario("decoy")
    plan = AttackPlan.of(sc.enemies, sc.params)
    p_ra = plan.p_ra_m
    e = Enemies(
        pos_m=p_ra + g.normal(size=(ne, 2)) * spread * g.choice([1.0, 10.0]),
        payload=np.ones(ne, dtype=np.int64),
        gcs_controlled=g.random(ne) < 0.5,
        gcs_pos_m=np.zeros((ne, 2)),
        functional=g.random(ne) < 0.8,
        speed_m_s=g.uniform(0.0, 8.0, ne),
        launch_tick=g.integers(0, 4, ne),
        role=g.integers(0, 2, ne),
        spoof_immune=np.zeros(ne, dtype=bool),
    )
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
    a = Allies(
        pos_m=ally_pos,
        heading_rad=np.zeros(n),
        eo_rad=np.zeros(n),
        functional=f_a,
        gcs_pos_m=np.zeros((n, 2)),
        radar_on=np.ones(n, dtype=bool),
        emp_used=np.zeros(n, dtype=bool),
    )
    tick = int(g.integers(0, 4))
    same(attacker.compiled()(e, a, tick, plan), attacker.reference(e, a, tick, plan), "command")


@pytest.mark.parametrize("red_link", [False, True])
def test_boundaries_are_those_of_the_references(red_link):
    """Exactly at r_N from an ally firing, exactly at r_RA from the area's centre (a grounded
    enemy, so that it stays there): inside, for the kernels as for the references."""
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
    with kernels(True):
        r1 = w1.step(act, ev)
    with kernels(False):
        r2 = w2.step(act, None if ev is None else ev.copy())
    assert list(r1.neutralized) == list(r2.neutralized) == [1]
    assert r1.outcome == r2.outcome == "defeat"
    _same_result(r1, r2)
    _same_world(w1, w2)


def test_link_loss_and_a_launch_at_the_next_tick_are_those_of_the_references():
    """An enemy that leaves its GCS's range this tick (lost with its link, so not moved) and
    one that launches at the next tick (seen by the sensors of x_{t+1}): the one-pass step of
    the world as the references."""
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
        with kernels(True):
            r1 = w1.step(act)
        with kernels(False):
            r2 = w2.step(act)
    assert spy.call_count == 2 and list(r1.lost_link) == list(r2.lost_link) == [0]
    det = w1.detections
    assert not w1.enemies.functional[0] and ((det.truth_kind == TRUTH_ENEMY) & (det.truth_index == 1)).any()
    _same_result(r1, r2)
    _same_world(w1, w2)


# a trial's digest: every tick's state, result and detections, and the random stream after it
TRIAL = """
import hashlib, sys
import numpy as np
from sim_vehicles.baselines import PursuitPolicy
from sim_vehicles.scenario import load_scenario
from sim_vehicles.world import World
h = hashlib.sha256()
for name, ticks in (("default", 150), ("decoy", 150), ("overloaded", 8)):
    w = World(load_scenario(name), seed=5)
    policy = PursuitPolicy()
    for _ in range(ticks):
        if not w.alive:
            break
        r = w.step(policy(w))
        for part in (w.allies, w.enemies, w.detections):
            for v in vars(part).values():
                if isinstance(v, np.ndarray):
                    h.update(np.ascontiguousarray(v).tobytes())
        h.update(repr((r.reward, r.ally_rewards.tolist(), r.neutralized.tolist(), w.tick, w.outcome)).encode())
    h.update(repr(w.rng.random()).encode())
print(h.hexdigest())
"""


@pytest.mark.integration
def test_a_trial_with_cuas_kernels_0_is_the_compiled_trial():
    """``CUAS_KERNELS=0`` in a fresh process (every kernel's reference) plays the trials of the
    default run (compiled) bit for bit."""

    def digest(value: str | None) -> str:
        env = {k: v for k, v in os.environ.items() if k != "CUAS_KERNELS"}
        if value is not None:
            env["CUAS_KERNELS"] = value
        out = subprocess.run([sys.executable, "-c", TRIAL], env=env, capture_output=True, text=True, check=True)
        return out.stdout.strip()

    compiled, readable = digest(None), digest("0")
    assert len(compiled) == len(hashlib.sha256().hexdigest()) and compiled == readable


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
    m[3] = -0.0
    same(row_sums(m), m.sum(axis=1), f"sums of {n}")
    same(row_sums(m), np.array([float(row.sum()) for row in m]), f"sums of {n}, one row at a time")  # the team reward


SPECIAL = [0.0, -0.0, 1.0, -1.0, 0.5, 1e300, -1e300, np.inf, -np.inf, np.nan, 1e-310, np.pi, -np.pi, 3 * np.pi]


@settings(max_examples=200, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(0, 30),
    n_gr=st.integers(0, 3),
    flags=st.sampled_from(["bool", "float", "int"]),
)
def test_compiled_sanitize_equals_its_reference(seed, n, n_gr, flags):
    g = np.random.default_rng(seed)

    def values(k, scale):
        v = g.normal(size=k) * scale
        pick = g.random(k) < 0.3
        v[pick] = g.choice(SPECIAL, size=int(pick.sum()))
        return v

    def flag():
        return {"bool": g.random(n) < 0.5, "float": values(n, 1.0), "int": g.integers(-1, 3, n)}[flags]

    with np.errstate(invalid="ignore"):
        act = Actions(
            speed_ratio=values(n, 1.0),
            move_angle_rad=values(n, 5.0),
            heading_rate=values(n, 1.0),
            eo_rate=values(n, 1.0),
            radar_on=flag(),
            emp=flag(),
            jam=flag(),
            spoof=flag(),
            hack=flag(),
            gr_rate=values(n_gr, 1.0),
        )
        ref = sanitize.reference(act)
        same(sanitize.compiled()(act), ref, "sanitized")
        with kernels(True):
            got = AllyActions(*act).sanitized()
    same(got.arrays(), ref, "AllyActions.sanitized")


def test_sanitize_refuses_arrays_of_different_lengths():
    act = AllyActions.hold(3)
    act.emp = np.zeros(2, dtype=bool)
    with pytest.raises(ValueError, match="differ in shape"):
        act.sanitized()
