"""The decision stack: one tick's commands, source tags, operator injection, a whole episode."""

import dataclasses
import math

import numpy as np
import pytest
import torch

import policies.experts
from policies.drone import Actor, actor_command, obs_dim
from policies.experts import ActorPolicy, Away, Heuristic
from policies.rollout import Observer, run_episode, summarize
from policies.stack import DecisionStack
from policies.supervision import Source
from policies.tracks import TrackArrays, from_truth
from sim_vehicles.inproc import InprocLink
from sim_vehicles.scenario import load_scenario
from tests.policies.test_kernels import NUMPY_IS_LIBM, readable_forms


@pytest.fixture
def setup():
    sc = load_scenario("default")
    link = InprocLink(sc)
    tick = link.reset(11)
    stack = DecisionStack(sc.params, Heuristic(), tactic="threat", expert=Away())
    return sc, link, tick, stack


def test_every_drone_gets_a_target_and_an_ai_tag(setup):
    sc, link, tick, stack = setup
    tracks = from_truth(link.world)
    actions, dec = stack.act(tick, tracks)
    n = len(tick.allies)
    assert actions.speed_ratio.shape == (n,)
    assert dec.has_target.all() and set(dec.target_id) <= set(tracks.ids)
    assert (dec.assign_source == Source.AI).all() and (dec.motion_source == Source.AI).all()


def test_expert_and_operator_commands_are_tagged(setup):
    sc, link, tick, stack = setup
    tracks = from_truth(link.world)
    n = len(tick.allies)
    expert_on = np.zeros(n, dtype=bool)
    expert_on[0] = True
    stack.supervisor.resize(n)
    stack.supervisor.move(1, 0.5, 1.25)
    other = int(tracks.ids[-1])
    stack.supervisor.assign(2, other)
    actions, dec = stack.act(tick, tracks, expert_on=expert_on)
    assert dec.motion_source[0] == Source.EXPERT
    assert dec.motion_source[1] == Source.OPERATOR
    assert actions.speed_ratio[1] == 0.5 and actions.move_angle_rad[1] == pytest.approx(1.25)
    assert dec.assign_source[2] == Source.OPERATOR and dec.target_id[2] == other
    # the expert (Away) flies drone 0 away from its target
    rel = dec.rel_m[0]
    assert np.cos(actions.move_angle_rad[0] - np.arctan2(rel[1], rel[0])) < -0.99


def test_heuristic_threat_wins_a_few_trials_on_truth():
    sc = load_scenario("default")
    link = InprocLink(sc)
    stack = DecisionStack(sc.params, Heuristic(), tactic="threat")
    obs = Observer("truth", link, sc)
    res = summarize([run_episode(link, stack, obs, s) for s in range(3)])
    assert res["success_rate"] == 1.0


# -- the compiled stack against its readable form -----------------------------------------------


def _same(name, got, want):
    """Bit for bit, the zeros' signs too; the values that come through an angle (numpy's arctan2,
    cos and sin in the readable form, libm's in the kernels) to 1e-12 where numpy's are not libm's."""
    got, want = np.asarray(got), np.asarray(want)
    assert got.dtype == want.dtype and got.shape == want.shape, name
    if name in _ANGLED and not NUMPY_IS_LIBM:
        np.testing.assert_allclose(got, want, rtol=1e-6 if got.dtype == np.float32 else 1e-12, atol=1e-12, err_msg=name)
    else:
        np.testing.assert_array_equal(got, want, err_msg=name)
        if got.dtype.kind == "f":
            np.testing.assert_array_equal(np.signbit(got), np.signbit(want), err_msg=name)


_ANGLED = {"move_angle_rad", "heading_rate", "eo_rate", "motion", "action"}


def _random_tracks(rng, world, k_extra):
    """The enemies' truth, shuffled, some dropped, some noise, a few tracks far off or within
    the effectors' range of a drone, ids at random."""
    truth = from_truth(world)
    keep = rng.random(len(truth)) < 0.8
    t = truth.select(keep)
    k = len(t) + k_extra
    extra = rng.uniform(-3000, 3000, (k_extra, 2))
    near = rng.random(k_extra) < 0.6
    extra[near] = world.allies.pos_m[rng.integers(len(world.allies.pos_m), size=int(near.sum()))] + rng.normal(
        0.0, 8.0, (int(near.sum()), 2)
    )
    pos = np.concatenate([t.pos_m + rng.normal(0.0, 3.0, t.pos_m.shape), extra])
    if k and rng.random() < 0.2:
        pos[rng.integers(k)] = pos[0]  # two tracks at one place
    vel = np.concatenate([t.vel_m_s, rng.normal(0.0, 5.0, (k_extra, 2))])
    ids = np.concatenate([np.flatnonzero(keep), rng.choice(np.arange(100, 1000), size=k_extra, replace=False)])
    if k_extra:  # one track that stays by the first drone, so that its effectors escalate to the EMP
        pos[len(t)] = world.allies.pos_m[0] + rng.normal(0.0, 2.0, 2)
        ids[len(t)] = 99
    order = rng.permutation(k)
    ids = ids[order].astype(np.int64)
    return TrackArrays(
        ids=ids,
        pos_m=pos[order],
        vel_m_s=vel[order],
        payload=rng.integers(-1, 4, k).astype(np.int64),
        gcs_controlled=rng.random(k) < 0.5,
        pos_std_m=None if rng.random() < 0.3 else rng.uniform(0.0, 8.0, k),
    )


@pytest.mark.parametrize(
    "seed, tactic, obs_velocity, ai_kind, expert_kind",
    [
        (0, "threat", False, "actor", "heuristic"),
        (1, "closest", True, "actor", "away"),
        (2, "threat", True, "heuristic", "heuristic"),
        (3, "threat", False, "actor", None),
        (4, "closest", False, "heuristic", "away"),
        (5, "threat", False, "actor", "heuristic"),
    ],
)
def test_stack_as_its_readable_form(monkeypatch, seed, tactic, obs_velocity, ai_kind, expert_kind):
    """Two stacks, one acting by the compiled passes and one by every readable form
    (``test_kernels.readable_forms``: the stack's, the supervision's, the tactics', the drone
    layer's, the expert's), see the same ticks (the first stack's actions drive the world), the
    same tracks, operator orders, expert drones and noise: every action and every field of the
    decision is the same, and so are the stacks' states (engagement counters, the tactics' current
    targets, fired tracks). The actor acts by torch's forward pass in the readable form: the two
    AIs here share the compiled one, whose commands the other form checks (test_drone.py)."""
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    sc = load_scenario("default")
    link = InprocLink(sc)
    tick = link.reset(seed)

    def make():
        ai = ActorPolicy(Actor(obs_dim(obs_velocity)), obs_velocity) if ai_kind == "actor" else Heuristic()
        expert = {"heuristic": Heuristic(), "away": Away(), None: None}[expert_kind]
        return DecisionStack(
            sc.params, ai, tactic=tactic, expert=expert, obs_velocity=obs_velocity, require_link_up=bool(seed % 2)
        )

    new, ref = make(), make()
    torch.manual_seed(seed)
    ref.ai = new.ai if ai_kind == "actor" else ref.ai  # one actor's parameters for both
    for step in range(60):
        n = len(tick.allies)
        allies = dataclasses.replace(
            tick.allies, functional=tick.allies.functional & (rng.random(n) < 0.9), link_up=rng.random(n) < 0.9
        )
        t = dataclasses.replace(tick, allies=allies)
        tracks = (
            TrackArrays.empty()
            if rng.random() < 0.1
            else _random_tracks(rng, link.world, int(rng.integers(0, 4)) if rng.random() < 0.2 else 3)
        )
        for s in (new, ref):  # the same operator orders on both
            s.supervisor.resize(n)
        if rng.random() < 0.3:
            d = int(rng.integers(n))
            tid = int(tracks.ids[rng.integers(len(tracks))]) if len(tracks) and rng.random() < 0.7 else 5000
            until = t.t_s + float(rng.integers(0, 3))
            for s in (new, ref):
                s.supervisor.assign(d, tid, until)
        if rng.random() < 0.3:
            d, sr, ang = int(rng.integers(n)), float(rng.uniform(-0.5, 1.5)), float(rng.uniform(-10, 10))
            for s in (new, ref):
                s.supervisor.move(d, sr, ang, t.t_s + 2.0)
        if rng.random() < 0.2:
            d = int(rng.integers(n))
            for s in (new, ref):
                s.supervisor.release(d)
        expert_on = rng.random(n) < 0.5 if rng.random() < 0.7 else None
        noise = rng.normal(0.0, 0.5, (n, 2)) if rng.random() < 0.5 else None
        if noise is not None and rng.random() < 0.1:
            noise[0, 1] = np.nan
        got_a, got_d = new.act(t, tracks, expert_on=expert_on, noise=noise)
        with monkeypatch.context() as m:
            readable_forms(m)
            if ai_kind == "actor":  # the compiled forward pass for both
                m.setattr(policies.experts, "actor_command", actor_command)
            want_a, want_d = ref.act(t, tracks, expert_on=expert_on, noise=noise)
        for f in dataclasses.fields(want_a):
            _same(f.name, getattr(got_a, f.name), getattr(want_a, f.name))
        for f in dataclasses.fields(want_d):
            _same(f.name, getattr(got_d, f.name), getattr(want_d, f.name))
        for name in ("ticks", "track_id"):
            _same(name, getattr(new.rules.engagement, name), getattr(ref.rules.engagement, name))
        _same("current_ids", new.tactic.current_ids, ref.tactic.current_ids)
        _same("fired_ids", new._fired_ids, ref._fired_ids)
        _same("orders", new.supervisor.orders.target_id, ref.supervisor.orders.target_id)
        tick = link.step(got_a)
        if tick.status.outcome is not None:
            tick = link.reset(seed + 100 + step)
            for s in (new, ref):
                s.reset()


def test_numpy_angles_are_libm_here():
    """Where numpy has no SIMD arctan2, cos and sin (x86-64 up to AVX2), its bits are libm's, so the
    compiled stack gives the trainings of the readable form bit for bit; elsewhere this says so."""
    if not NUMPY_IS_LIBM:
        pytest.skip("numpy's arctan2/cos/sin are not libm's on this CPU (AVX-512): the stack agrees to 1e-12")
    special = np.array([0.0, -0.0, np.inf, -np.inf, np.nan, 1e-300, -1e-300, np.pi, -np.pi])
    for y in special:
        for x in special:
            a, b = float(np.arctan2(y, x)), math.atan2(y, x)
            assert (a == b or (a != a and b != b)) and math.copysign(1, a) == math.copysign(1, b)


def test_arrays_of_the_wrong_length_are_an_error_not_a_read_past_the_end(setup):
    """The compiled passes read their arrays unchecked: the stack shapes each to its drones and
    tracks first, so a wrong length is a ValueError."""
    sc, link, tick, stack = setup
    tracks = from_truth(link.world)
    n = len(tick.allies)
    with pytest.raises(ValueError):
        stack.act(tick, tracks, expert_on=np.ones(n - 1, dtype=bool))
    with pytest.raises(ValueError):
        stack.act(tick, tracks, noise=np.zeros((n + 2, 2)))
    short = dataclasses.replace(tracks, gcs_controlled=tracks.gcs_controlled[:-1])
    with pytest.raises(ValueError):
        stack.act(tick, short)
    bad = dataclasses.replace(tick, allies=dataclasses.replace(tick.allies, heading_rad=tick.allies.heading_rad[:1]))
    with pytest.raises(ValueError):
        stack.act(bad, tracks)
    actions, _ = stack.act(tick, tracks)  # and the stack still acts
    assert actions.speed_ratio.shape == (n,)
