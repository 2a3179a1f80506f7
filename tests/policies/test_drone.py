"""Drone layer: encodings, one network for any number of drones, effectors and pointing by rule."""

import math

import numpy as np
import pytest
import torch

from policies.drone import (
    Actor,
    Critic,
    DroneRows,
    DroneRules,
    RuleParams,
    actor_command,
    flatten,
    from_command,
    layer_sizes,
    observe,
    rules_fire,
    rules_point,
    to_command,
)
from policies.experts import ActorPolicy, Away, Heuristic
from policies.tracks import TrackArrays


def test_command_round_trip():
    cmd = np.array([[0.3, 0.5], [1.0, -3.0], [0.0, math.pi - 1e-3]])
    assert np.allclose(to_command(from_command(cmd)), cmd)


def test_observation_is_the_relative_position_at_three_scales():
    x = observe(np.array([[30.0, 40.0]]))[0]
    assert x[:2] == pytest.approx([0.6, 0.8])
    assert x[2:] == pytest.approx([math.tanh(5.0), math.tanh(0.5), math.tanh(0.05)], abs=1e-6)
    assert observe(np.zeros((1, 2)), np.array([[5.0, 0.0]])).shape == (1, 7)


@pytest.mark.parametrize("n", [1, 5, 150])
def test_one_network_for_any_number_of_drones(n):
    actor, critic = Actor(5), Critic(5)
    x = torch.from_numpy(observe(np.random.default_rng(0).normal(size=(n, 2)) * 100))
    a = actor(x)
    assert a.shape == (n, 3) and critic(x, a).shape == (n,)
    assert torch.all((a[:, 0] >= 0) & (a[:, 0] <= 1))
    assert torch.allclose((a[:, 1:] ** 2).sum(dim=1), torch.ones(n), atol=1e-4)


def tr(pos, rf):
    k = len(pos)
    return TrackArrays(
        ids=np.arange(k) + 7,
        pos_m=np.asarray(pos, dtype=float),
        vel_m_s=np.zeros((k, 2)),
        payload=np.full(k, -1),
        gcs_controlled=np.asarray(rf),
    )


def rules():
    return DroneRules(RuleParams(fire_range_m=10.0, escalate_ticks=2, emp_ticks=4), 0.2, math.pi, 5.0, 1.0)


def apply(r: DroneRules, ally_pos, rows, tracks):
    """One tick of the rules for drones at ``ally_pos``, heading 0, all ok, the EMP allowed: the
    effectors (``rules_fire``) and the pointing at the bearings to their targets (``rules_point``)."""
    n = len(rows)
    drones = DroneRows(
        pos_m=np.asarray(ally_pos, dtype=float),
        heading_rad=np.zeros(n),
        eo_rad=np.zeros(n),
        ok=np.ones(n, dtype=bool),
        functional=np.ones(n, dtype=bool),
    )
    rows = np.asarray(rows, dtype=np.int64)
    fire = rules_fire(drones, rows, np.ones(n, dtype=bool), tracks.rows, r.counters(n), r.knobs)
    return fire, rules_point(np.arctan2(fire.rel_m[:, 1], fire.rel_m[:, 0]), drones, fire.has, r.knobs)


def test_effector_follows_what_works_on_the_target():
    r = rules()
    allies = np.zeros((3, 2))
    tracks = tr([[5.0, 0.0], [0.0, 8.0], [50.0, 0.0]], [True, False, False])
    fire, _ = apply(r, allies, [0, 1, 2], tracks)
    assert fire.link.tolist() == [True, False, False]  # jamming and hacking
    assert fire.spoof.tolist() == [False, True, False]  # pre-programmed: spoofing
    assert not fire.emp.any()  # the third is out of range: nothing fires


def test_escalation_then_emp_last():
    r = rules()
    tracks = tr([[5.0, 0.0]], [False])
    seen = []
    for _ in range(6):
        fire, _ = apply(r, np.zeros((1, 2)), [0], tracks)
        seen.append((bool(fire.spoof[0]), bool(fire.link[0]), bool(fire.emp[0])))
    assert seen[0] == (True, False, False)
    assert seen[2] == (True, True, False)  # after escalate_ticks: every non-EMP effector
    assert seen[4] == (True, True, True)  # EMP only after emp_ticks


def test_heading_and_eo_point_at_the_target():
    r = rules()
    tracks = tr([[0.0, 100.0]], [False])  # bearing pi/2, heading 0: turn left at full rate
    _, pointing = apply(r, np.zeros((1, 2)), [0], tracks)
    assert pointing.heading_rate[0] == 1.0
    # EO: the remaining angle after this tick's turn (pi/2 - 0.2), reachable at pi rad/s in one tick
    assert pointing.eo_rate[0] == pytest.approx((math.pi / 2 - 0.2) / math.pi)
    _, pointing = apply(r, np.zeros((1, 2)), [-1], tracks)  # no target: scan, EO straight ahead
    assert pointing.heading_rate[0] == 1.0 and pointing.eo_rate[0] == 0.0


def test_heuristic_leads_the_target_and_lands_on_it():
    h = Heuristic(10.0, 1.0)
    cmd = h.act(np.array([[0.0, 100.0], [3.0, 0.0]]), np.array([[5.0, 0.0], [0.0, 0.0]]))
    assert cmd[0, 0] == 1.0 and 0 < cmd[0, 1] < math.pi / 2  # aims ahead of a target moving +x
    assert cmd[1] == pytest.approx([0.3, 0.0])  # 3 m away, stationary: 0.3 of top speed, straight at it
    away = Away().act(np.array([[1.0, 0.0]]), np.zeros((1, 2)))
    assert away[0, 1] == pytest.approx(math.pi) or away[0, 1] == pytest.approx(-math.pi)


def torch_commands(actor: Actor, rel, vel, obs_velocity: bool) -> np.ndarray:
    with torch.no_grad():
        return to_command(actor(torch.from_numpy(observe(rel, vel if obs_velocity else None))).numpy())


@pytest.mark.parametrize("hidden,obs_velocity", [((64, 64), False), ((32,), False), ((16, 16, 16), True)])
def test_actor_policy_acts_as_the_torch_actor(hidden, obs_velocity):
    """The compiled forward pass gives torch's commands to float32 rounding (the hidden layers'
    bits, the output layer's to the last bit or two), for any number of rows."""
    torch.manual_seed(3)
    actor = Actor(7 if obs_velocity else 5, hidden)
    want_params = [p.detach().clone() for p in actor.parameters()]
    pol = ActorPolicy(actor, obs_velocity)
    assert all(torch.equal(a, b) for a, b in zip(want_params, actor.parameters()))  # flattened, values kept
    rng = np.random.default_rng(0)
    for m in (1, 2, 5, 64):
        rel = rng.normal(size=(m, 2)) * 10 ** rng.uniform(-1, 3.5, size=(m, 1))
        vel = rng.normal(size=(m, 2)) * 5
        got, want = pol.act(rel, vel), torch_commands(actor, rel, vel, obs_velocity)
        assert got.shape == (m, 2) and got.dtype == np.float64
        assert np.abs(got - want).max() < 1e-6
        assert np.all((got[:, 0] >= 0) & (got[:, 0] <= 1) & (np.abs(got[:, 1]) <= math.pi))


@pytest.mark.parametrize("hidden,obs_velocity", [((64, 64), False), ((16, 16, 16), True)])
def test_actor_command_s_readable_form_is_torch_s_forward_pass(hidden, obs_velocity):
    """``actor_command``'s readable form is ``Actor``'s forward pass on the same parameters, bit for
    bit; the compiled pass is held to it to float32 rounding (it sums with fused multiply-adds)."""
    torch.manual_seed(5)
    actor = Actor(7 if obs_velocity else 5, hidden)
    flat, sizes = flatten(list(actor.parameters())).detach().numpy(), layer_sizes(actor.net)
    rng = np.random.default_rng(2)
    for m in (0, 1, 3, 64):
        rel = rng.normal(size=(m, 2)) * 10 ** rng.uniform(-1, 3.5, size=(m, 1))
        vel = rng.normal(size=(m, 2)) * 5
        obs = observe(rel, vel if obs_velocity else None)
        want = torch_commands(actor, rel, vel, obs_velocity)
        got = actor_command.reference(obs, flat, sizes)
        assert got.dtype == want.dtype == np.float64 and got.shape == want.shape == (m, 2)
        assert got.tobytes() == want.tobytes()
        assert np.abs(actor_command.compiled()(obs, flat, sizes) - got).max(initial=0.0) < 1e-6


def test_actor_policy_reads_the_current_parameters():
    """The policy acts with the parameters as they are now: after an optimizer step, a
    ``load_state_dict``, and for the learner's actor (already a view of its flat tensor)."""
    from policies.learner import Learner
    from policies.train_config import TrainConfig

    rng = np.random.default_rng(1)
    rel, vel = rng.normal(size=(5, 2)) * 100, rng.normal(size=(5, 2))
    actor = Actor(5)
    pol = ActorPolicy(actor, False)
    before = pol.act(rel, vel)
    opt = torch.optim.Adam(actor.parameters(), lr=0.1)
    actor(torch.from_numpy(observe(rel))).sum().backward()
    opt.step()
    after = pol.act(rel, vel)
    assert np.abs(after - before).max() > 1e-3
    assert np.abs(after - torch_commands(actor, rel, vel, False)).max() < 1e-6
    actor.load_state_dict(Actor(5).state_dict())
    assert np.abs(pol.act(rel, vel) - torch_commands(actor, rel, vel, False)).max() < 1e-6

    lr = Learner(TrainConfig(), torch.device("cpu"))
    pol = ActorPolicy(lr.actor, False)
    assert lr.actor.net[0].weight.untyped_storage().data_ptr() == lr._online.flat.untyped_storage().data_ptr()
    before = pol.act(rel, vel)
    x = torch.from_numpy(observe(rel))
    batch = {
        "obs": x.numpy(),
        "act": np.tile(np.float32([[1.0, 0.0, 1.0]]), (5, 1)),
        "rew": np.ones(5),
        "rew_h": np.zeros(5),
        "next_obs": x.numpy(),
        "done": np.zeros(5),
    }
    for _ in range(4):
        lr.update(batch, np.ones(5, dtype=bool))
    after = pol.act(rel, vel)
    assert np.abs(after - before).max() > 0
    assert np.abs(after - torch_commands(lr.actor, rel, vel, False)).max() < 1e-6


def test_observe_and_from_command_bit_for_bit_as_their_array_forms():
    """The observation and the action encoding give the bits of their plain numpy forms
    (``np.linalg.norm``, concatenation, ``astype``): zero and negative-zero rows, tiny and far
    targets, with and without the velocity, speed ratios beyond [0, 1]."""
    rng = np.random.default_rng(7)
    for t in range(400):
        m = int(rng.integers(0, 9))
        rel = rng.normal(size=(m, 2)) * 10 ** rng.uniform(-8, 4, size=(m, 1))
        if m:
            rel[0] = (0.0, 0.0) if t % 2 else (-0.0, 0.0)
        vel = rng.normal(size=(m, 2)) * 7
        d = np.linalg.norm(rel, axis=1)
        cols = [
            rel / np.maximum(d, 1e-6)[:, None],
            np.tanh(d / 10.0)[:, None],
            np.tanh(d / 100.0)[:, None],
            np.tanh(d / 1000.0)[:, None],
        ]
        for v in (None, vel):
            want = np.concatenate(cols + ([] if v is None else [v / 10.0]), axis=1).astype(np.float32)
            got = observe(rel, v)
            assert (
                got.dtype == want.dtype
                and np.array_equal(got, want)
                and np.array_equal(np.signbit(got), np.signbit(want))
            )
        cmd = np.stack((rng.uniform(-0.5, 1.5, m), rng.uniform(-7, 7, m)), axis=1)
        want = np.stack((np.clip(cmd[:, 0], 0.0, 1.0), np.cos(cmd[:, 1]), np.sin(cmd[:, 1])), axis=1).astype(np.float32)
        got = from_command(cmd)
        assert (
            got.dtype == want.dtype and np.array_equal(got, want) and np.array_equal(np.signbit(got), np.signbit(want))
        )
