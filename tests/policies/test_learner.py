"""The learner's step 3 on hand-worked tensors, the Q-filter, buffers, step 2, determinism."""

import math

import numpy as np
import pytest
import torch
from torch import nn

from policies.buffers import Buffer, sample_batch
from policies.learner import Learner
from policies.train_config import TrainConfig, epsilon
from policies.training import train


def constant_net(net: nn.Sequential, bias) -> None:
    with torch.no_grad():
        for m in net:
            if isinstance(m, nn.Linear):
                m.weight.zero_()
                m.bias.zero_()
        net[-1].bias.copy_(torch.as_tensor(bias, dtype=torch.float32))


def hand_learner(compiled: bool = True, **kw) -> Learner:
    cfg = TrainConfig(
        hidden=(4,),
        gamma=0.9,
        lambda_q=1e-4,
        lambda_g=1e-3,
        beta=0.5,
        policy_delay=1,
        lr_critic=1e-8,
        lr_actor=1e-8,
        grad_clip=0.0,
        compiled_update=compiled,
        **kw,
    )
    torch.manual_seed(0)
    lr = Learner(cfg, torch.device("cpu"))
    for q in (lr.q1, lr.q2, lr.q1_t, lr.q2_t):
        constant_net(q.net, [2.0])  # Q == 2 everywhere
    for a in (lr.actor, lr.actor_t):
        constant_net(a.net, [0.0, 3.0, 4.0])  # g == (0.5, 0.6, 0.8), z == (0, 3, 4)
    return lr


def batch2():
    return {
        "obs": np.zeros((2, 5), dtype=np.float32),
        "act": np.array([[1.0, 0.0, 1.0], [0.0, 1.0, 0.0]], dtype=np.float32),
        "rew": np.array([1.0, 0.5], dtype=np.float32),
        "rew_h": np.array([0.0, -0.25], dtype=np.float32),
        "next_obs": np.zeros((2, 5), dtype=np.float32),
        "done": np.array([0.0, 1.0], dtype=np.float32),
    }


BACKENDS = pytest.mark.parametrize("compiled", [True, False], ids=["compiled", "torch"])


@BACKENDS
def test_losses_on_hand_worked_tensors(compiled):
    lr = hand_learner(compiled)
    out = lr.update(batch2(), np.array([True, False]))
    # y = r + r_H + gamma (1 - done) Q' = [1 + 0.9 * 2, 0.5 - 0.25] = [2.8, 0.25]
    # L_Q = 2 * mean((2 - y)^2) + lambda_q * 2 * mean(Q^2) = (0.64 + 3.0625) + 1e-4 * 8
    assert out["critic_loss"] == pytest.approx(3.7025 + 8e-4, abs=1e-5)
    # L_g = beta * (-Q / |Q|) + (1 - beta) * ||g - u_H||^2 + lambda_g ||z||^2
    #     = 0.5 * -1 + 0.5 * (0.25 + 0.36 + 0.04) + 1e-3 * 25
    assert out["bc_loss"] == pytest.approx(0.65, abs=1e-5)
    assert out["actor_loss"] == pytest.approx(-0.5 + 0.325 + 0.025, abs=1e-5)


@BACKENDS
def test_bc_only_on_human_rows(compiled):
    lr = hand_learner(compiled)
    out = lr.update(batch2(), np.array([False, False]))
    assert out["bc_loss"] == 0.0
    assert out["actor_loss"] == pytest.approx(-0.5 + 0.025, abs=1e-5)


def cos_critics(lr: Learner) -> None:
    """Critics that prefer moving along +x: Q(x, u) = relu(cos u^MA + 2) - 2 = cos u^MA."""
    for q in (lr.q1, lr.q2, lr.q1_t, lr.q2_t):
        constant_net(q.net, [-2.0])
        with torch.no_grad():
            q.net[0].weight[0, 5 + 1] = 1.0  # the input after the 5 observation columns: u^SR, cos, sin
            q.net[0].bias[0] = 2.0
            q.net[2].weight[0, 0] = 1.0


@BACKENDS
@pytest.mark.parametrize("advice_cos, passes", [(-1.0, 0.0), (1.0, 1.0)])
def test_q_filter_drops_bad_advice_and_keeps_good_advice(compiled, advice_cos, passes):
    lr = hand_learner(compiled, q_filter=True)
    cos_critics(lr)
    b = batch2()
    b["act"][:] = [1.0, advice_cos, 0.0]  # the expert's action on both rows
    out = lr.update(b, np.array([True, True]))
    assert out["q_filter_pass"] == passes  # the actor's own action has cos 0.6
    if passes == 0.0:
        assert out["bc_loss"] == 0.0


@BACKENDS
def test_without_q_filter_bad_advice_is_imitated(compiled):
    lr = hand_learner(compiled, q_filter=False)
    cos_critics(lr)
    b = batch2()
    b["act"][:] = [1.0, -1.0, 0.0]
    out = lr.update(b, np.array([True, True]))
    assert out["q_filter_pass"] == 1.0 and out["bc_loss"] > 2.0


def test_sample_batch_draws_from_b_h_with_the_advice_probability():
    rng = np.random.default_rng(0)
    bh, ba = Buffer(100, 5), Buffer(100, 5)
    for b, v in ((bh, 1.0), (ba, 0.0)):
        b.add(
            obs=np.zeros((50, 5)),
            act=np.zeros((50, 3)),
            rew=np.full(50, v),
            rew_h=np.zeros(50),
            next_obs=np.zeros((50, 5)),
            done=np.zeros(50),
        )
    batch, human = sample_batch(rng, bh, ba, 20000, 0.2)
    assert human.mean() == pytest.approx(0.2, abs=0.01)
    assert np.array_equal(batch["rew"] == 1.0, human)
    _, human0 = sample_batch(rng, bh, ba, 100, 0.0)
    assert not human0.any()


def _sample_batch_by_get(rng, b_h, b_a, n, advice):
    """``sample_batch`` as ``Buffer.get`` and ``np.concatenate`` (the reference of its one pass)."""
    n_h = int(rng.binomial(n, advice)) if len(b_h) else 0
    if len(b_a) == 0:
        n_h = n
    parts, human = [], []
    if n_h:
        parts.append(b_h.get(rng.integers(0, len(b_h), size=n_h)))
        human.append(np.ones(n_h, dtype=bool))
    if n - n_h:
        parts.append(b_a.get(rng.integers(0, len(b_a), size=n - n_h)))
        human.append(np.zeros(n - n_h, dtype=bool))
    return {k: np.concatenate([p[k] for p in parts]) for k in Buffer.FIELDS}, np.concatenate(human)


@pytest.mark.parametrize(
    "n_h_rows, n_a_rows, advice", [(0, 40, 0.3), (40, 0, 0.3), (7, 40, 0.0), (7, 40, 1.0), (30, 45, 0.2), (1, 1, 0.5)]
)
def test_sample_batch_is_the_rows_buffer_get_gives(n_h_rows, n_a_rows, advice):
    """The batch's one pass (``kernels.ring_gather``) gives ``Buffer.get``'s rows, B_H's first,
    from the same draws of the generator, which it leaves in the same state; the buffers hold
    random rows, NaN and -0.0 among them, across the ring's wrap."""
    g = np.random.default_rng(n_h_rows * 100 + n_a_rows)
    bufs = []
    for m in (n_h_rows, n_a_rows):
        b = Buffer(32, 5)
        for lo in range(0, m, 9):  # in chunks: more rows than the capacity wrap the ring
            k = min(9, m - lo)
            obs = g.normal(size=(k, 5))
            obs[g.random((k, 5)) < 0.05] = np.nan
            obs[g.random((k, 5)) < 0.05] = -0.0
            b.add(
                obs=obs,
                act=g.normal(size=(k, 3)),
                rew=g.normal(size=k),
                rew_h=g.normal(size=k),
                next_obs=g.normal(size=(k, 5)),
                done=(g.random(k) < 0.3).astype(float),
            )
        bufs.append(b)
    for n in (1, 5, 128):
        r1, r2 = np.random.default_rng(n), np.random.default_rng(n)
        got, human = sample_batch(r1, *bufs, n, advice)
        want, want_human = _sample_batch_by_get(r2, *bufs, n, advice)
        assert np.array_equal(human, want_human)
        for k in Buffer.FIELDS:
            assert got[k].dtype == want[k].dtype and got[k].shape == want[k].shape, k
            assert got[k].tobytes() == want[k].tobytes(), k
        assert r1.random() == r2.random()


def test_ring_buffer_wraps():
    b = Buffer(4, 5)
    for v in range(6):
        b.add(
            obs=np.zeros((1, 5)),
            act=np.zeros((1, 3)),
            rew=np.array([v]),
            rew_h=np.zeros(1),
            next_obs=np.zeros((1, 5)),
            done=np.zeros(1),
        )
    assert len(b) == 4 and sorted(b.rew.tolist()) == [2, 3, 4, 5]


def test_epsilon_diminishes_linearly_to_its_floor():
    cfg = TrainConfig(eps_start=1.0, eps_end=0.1, eps_decay_trials=10)
    assert epsilon(cfg, 0) == 1.0 and epsilon(cfg, 5) == pytest.approx(0.55) and epsilon(cfg, 50) == pytest.approx(0.1)


def small_cfg(**kw):
    base = dict(link="inproc", observation="truth", trials=2, learning_starts=200, log_updates=100, seed=3)
    base.update(kw)
    return TrainConfig(**base)


def test_same_seed_same_first_updates():
    a = train(small_cfg(), None)["update_log"]
    b = train(small_cfg(), None)["update_log"]
    assert len(a) == 100
    for x, y in zip(a, b):
        for k in x:
            assert x[k] == pytest.approx(y[k], abs=1e-9, nan_ok=True)
    c = train(small_cfg(seed=4), None)["update_log"]
    assert any(x["critic_loss"] != y["critic_loss"] for x, y in zip(a, c))


def _buffer_rows(st: dict) -> np.ndarray:
    """A checkpointed buffer's rows (obs, act, rew, next_obs, done) side by side, as the float32 it stores."""
    return np.hstack([st["obs"], st["act"], st["rew"][:, None], st["next_obs"], st["done"][:, None]])


def _transition_rows(trs: list, keep) -> np.ndarray:
    """The same columns of the transitions ``trs`` (in order) whose source passes ``keep``, as float32."""
    parts = [np.hstack([t.obs, t.act, t.rew[:, None], t.next_obs, t.done[:, None]])[keep(t.source)] for t in trs]
    return np.concatenate(parts).astype(np.float32)


def _train_and_watch(monkeypatch, out, **kw) -> tuple[dict, list, dict]:
    """A training; every tick's transitions as produced (before step 2), and B_H and B_A as its
    checkpoint names them."""
    import policies.training as training_mod
    from policies import checkpoint

    produced: list = []
    real = training_mod.transitions

    def spy(*a, **k):
        tr = real(*a, **k)
        produced.append(tr)
        return tr

    monkeypatch.setattr(training_mod, "transitions", spy)
    r = train(small_cfg(trials=1, **kw), out)
    return r, produced, checkpoint.read(out / "last.pt")


def test_training_routes_expert_samples_to_b_h(monkeypatch, tmp_path):
    """Step 2: every transition the expert (or the operator) drove goes into B_H, every other one
    into B_A, each once and in order: the buffers hold exactly the transitions the training produced,
    split by their source (read from the transitions, not through ``is_human``)."""
    from policies.supervision import Source

    def human(s):
        return np.isin(s, (int(Source.EXPERT), int(Source.OPERATOR)))

    def not_human(s):
        return ~human(s)

    r, produced, ck = _train_and_watch(monkeypatch, tmp_path / "a", advice=0.5)
    assert r["ticks"] > 0 and r["updates"] > 0
    b_h, b_a = ck["b_h"], ck["b_a"]
    sources = np.concatenate([t.source for t in produced])
    n_human = int(human(sources).sum())
    assert 0 < n_human < sources.size  # both kinds (advice 0.5: the expert flies half the exploring drones)
    assert b_h["size"] + b_a["size"] < small_cfg().buffer_size  # no ring wrapped: every row is still there
    assert (b_h["size"], b_a["size"]) == (n_human, sources.size - n_human)
    np.testing.assert_array_equal(_buffer_rows(b_h), _transition_rows(produced, human))
    np.testing.assert_array_equal(_buffer_rows(b_a), _transition_rows(produced, not_human))
    # advice 0: the expert never flies, so B_H stays empty and B_A takes every transition
    r0, produced0, ck0 = _train_and_watch(monkeypatch, tmp_path / "b", advice=0.0)
    sources0 = np.concatenate([t.source for t in produced0])
    assert r0["ticks"] > 0 and not human(sources0).any()
    assert ck0["b_h"]["size"] == 0 and ck0["b_a"]["size"] == sources0.size > 0
    np.testing.assert_array_equal(_buffer_rows(ck0["b_a"]), _transition_rows(produced0, not_human))


def random_batches(n: int, rows: int = 64, seed: int = 0) -> list:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        out.append(
            (
                {
                    "obs": rng.standard_normal((rows, 5), dtype=np.float32),
                    "act": rng.random((rows, 3), dtype=np.float32),
                    "rew": rng.standard_normal(rows),
                    "rew_h": -rng.random(rows),
                    "next_obs": rng.standard_normal((rows, 5), dtype=np.float32),
                    "done": (rng.random(rows) < 0.1).astype(float),
                },
                rng.random(rows) < 0.3,
            )
        )
    return out


def parameters(lr: Learner) -> list:
    return [
        p.detach().clone()
        for name in ("actor", "q1", "q2", "actor_t", "q1_t", "q2_t")
        for p in getattr(lr, name).parameters()
    ]


@pytest.mark.parametrize("clip", [10.0, 0.05, 0.0])
def test_flat_adam_is_torch_adam_over_the_parameters(monkeypatch, clip):
    """The update's Adam and Polyak averaging on flat tensors give the bits of
    ``torch.optim.Adam(foreach=True)`` over each network's parameters with ``clip_grad_norm_``
    (0.05: every step clipped) and of the per-parameter averaging."""
    import policies.learner as learner_mod

    cfg = TrainConfig(grad_clip=clip, policy_delay=2, compiled_update=False)
    batches = random_batches(30)
    torch.manual_seed(0)
    flat = Learner(cfg, torch.device("cpu"))
    torch.manual_seed(0)
    plain = Learner(cfg, torch.device("cpu"))
    optimizers = {}

    def plain_step(opt, vec, params, clip_):  # what the update did before the flat tensors
        key = id(vec)
        if key not in optimizers:
            optimizers[key] = torch.optim.Adam(params, lr=opt.param_groups[0]["lr"], foreach=True)
        if clip_ > 0:
            torch.nn.utils.clip_grad_norm_(params, clip_, foreach=True)
        optimizers[key].step()

    def plain_polyak(target, online, tau):
        with torch.no_grad():
            torch._foreach_mul_(target.params, 1.0 - tau)
            torch._foreach_add_(target.params, online.params, alpha=tau)

    got = [flat.update(*b) for b in batches]
    monkeypatch.setattr(learner_mod, "_step", plain_step)
    monkeypatch.setattr(learner_mod, "_polyak", plain_polyak)
    want = [plain.update(*b) for b in batches]
    assert got == want
    for a, b in zip(parameters(flat), parameters(plain)):
        assert torch.equal(a, b)
    # the checkpoint's optimizer state is torch's per-parameter one
    st = flat.state()
    for name, params in (("opt_actor", plain._actor_params), ("opt_critic", plain._critic_params)):
        mine, theirs = (
            st[name],
            optimizers[id(getattr(plain, "_actor_vec" if name == "opt_actor" else "_critic_vec"))].state_dict(),
        )
        assert mine["param_groups"] == theirs["param_groups"]
        assert mine["state"].keys() == theirs["state"].keys() == set(range(len(params)))
        for i in mine["state"]:
            for k in ("step", "exp_avg", "exp_avg_sq"):
                assert torch.equal(mine["state"][i][k], theirs["state"][i][k])


@BACKENDS
def test_state_round_trip_continues_the_same_updates(compiled):
    cfg = TrainConfig(policy_delay=2, compiled_update=compiled)
    batches = random_batches(40, seed=1)
    torch.manual_seed(0)
    a = Learner(cfg, torch.device("cpu"))
    for b in batches[:20]:
        a.update(*b)
    st = a.state()
    b_ = Learner(cfg, torch.device("cpu"))
    b_.load(st)
    b_.updates = a.updates  # as a resumed run sets it from the checkpoint
    cont = [a.update(*b) for b in batches[20:]]
    assert [b_.update(*b) for b in batches[20:]] == cont
    for x, y in zip(parameters(a), parameters(b_)):
        assert torch.equal(x, y)
    a.load(st)  # into a learner that has been updating (its optimizer's state tensors replaced)
    a.updates = 20
    assert [a.update(*b) for b in batches[20:]] == cont
    # a state saved before the first update (no optimizer state yet) loads too
    fresh = Learner(cfg, torch.device("cpu")).state()
    assert fresh["opt_critic"]["state"] == {}
    d = Learner(cfg, torch.device("cpu"))
    d.load(fresh)
    d.update(*batches[0])
    # the saved tensors are copies, not views of the learner's flat tensors
    net = a.network_state()
    assert all(v.untyped_storage().nbytes() == v.numel() * v.element_size() for v in net.values())


def test_adding_selected_rows_is_adding_them_masked():
    """``Buffer.add_selected`` (one compiled pass) leaves the state ``add`` of the selected rows
    leaves: slots (across the ring's wrap), float32 values of float64 rewards, size and pointer."""
    from policies.buffers import Buffer

    g = np.random.default_rng(4)
    one, two = Buffer(7, 5), Buffer(7, 5)
    for _ in range(12):
        m = int(g.integers(0, 6))
        rows = (
            g.normal(size=(m, 5)).astype(np.float32),
            g.normal(size=(m, 3)).astype(np.float32),
            g.normal(size=m) * 1e3,
            g.normal(size=m),
            g.normal(size=(m, 5)).astype(np.float32),
            (g.random(m) < 0.3).astype(np.float32),
        )
        sel = g.random(m) < 0.6
        one.add_selected(sel, *rows)
        two.add(**{name: v[sel] for name, v in zip(Buffer.FIELDS, rows)})
        assert (one.size, one.ptr) == (two.size, two.ptr)
        for name in Buffer.FIELDS:
            assert getattr(one, name).tobytes() == getattr(two, name).tobytes(), name


def test_routing_with_reward_advice_is_the_array_code():
    """``learner.route`` (one compiled pass) leaves in B_H and B_A what the array code it
    replaced leaves: r_H = -r_h_scale |a - from_command(u_H)|^2 in float32 on the graded rows,
    0 elsewhere, and each row in B_H when its source is the expert or the operator."""
    from types import SimpleNamespace

    from policies.buffers import Buffer, route
    from policies.drone import from_command
    from policies.supervision import is_human

    g = np.random.default_rng(8)
    new_h, new_a, ref_h, ref_a = Buffer(9, 5), Buffer(9, 5), Buffer(9, 5), Buffer(9, 5)
    for _ in range(20):
        m = int(g.integers(0, 7))
        tr = SimpleNamespace(
            obs=g.normal(size=(m, 5)).astype(np.float32),
            act=g.normal(size=(m, 3)).astype(np.float32),
            rew=g.normal(size=m) * 1e3,
            next_obs=g.normal(size=(m, 5)).astype(np.float32),
            done=g.random(m) < 0.3,
            source=g.integers(0, 4, m).astype(np.int8),
        )
        graded = g.random(m) < 0.5
        cmd_h = np.stack((g.uniform(-0.5, 1.5, int(graded.sum())), g.uniform(-7, 7, int(graded.sum()))), axis=1)
        if cmd_h.size and g.random() < 0.3:
            cmd_h[0, 0] = np.nan
        scale = float(g.choice([0.25, 1.0, 3.7]))
        route(graded, cmd_h, np.float32(-scale), tr, new_h, new_a)
        rew_h = np.zeros(m)
        if graded.any():
            rew_h[graded] = -scale * ((tr.act[graded] - from_command(cmd_h)) ** 2).sum(axis=1)
        human = is_human(tr.source)
        rows = (tr.obs, tr.act, tr.rew, rew_h, tr.next_obs, tr.done.astype(np.float32))
        ref_h.add(**{name: v[human] for name, v in zip(Buffer.FIELDS, rows)})
        ref_a.add(**{name: v[~human] for name, v in zip(Buffer.FIELDS, rows)})
        ang = cmd_h[:, 1]  # the kernel's cos and sin are libm's: numpy's bits up to AVX2, not with AVX-512
        libm = np.array_equal(np.cos(ang), [math.cos(a) for a in ang]) and np.array_equal(
            np.sin(ang), [math.sin(a) for a in ang]
        )
        for new, ref in ((new_h, ref_h), (new_a, ref_a)):
            assert (new.size, new.ptr) == (ref.size, ref.ptr)
            for name in Buffer.FIELDS:
                if name == "rew_h" and not libm:
                    np.testing.assert_allclose(new.rew_h, ref.rew_h, rtol=1e-6, atol=1e-7)
                else:
                    assert getattr(new, name).tobytes() == getattr(ref, name).tobytes(), name
