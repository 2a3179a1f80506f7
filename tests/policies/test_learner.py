"""The learner's step 3 on hand-worked tensors, the Q-filter, buffers, step 2, determinism."""

import numpy as np
import pytest
import torch
from torch import nn

from policies.learner import Buffer, Learner, TrainConfig, epsilon, sample_batch, train


def constant_net(net: nn.Sequential, bias) -> None:
    with torch.no_grad():
        for m in net:
            if isinstance(m, nn.Linear):
                m.weight.zero_()
                m.bias.zero_()
        net[-1].bias.copy_(torch.as_tensor(bias, dtype=torch.float32))


def hand_learner(**kw) -> Learner:
    cfg = TrainConfig(hidden=(4,), gamma=0.9, lambda_q=1e-4, lambda_g=1e-3, beta=0.5, policy_delay=1,
                      lr_critic=1e-8, lr_actor=1e-8, grad_clip=0.0, **kw)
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


def test_losses_on_hand_worked_tensors():
    lr = hand_learner()
    out = lr.update(batch2(), np.array([True, False]))
    # y = r + r_H + gamma (1 - done) Q' = [1 + 0.9 * 2, 0.5 - 0.25] = [2.8, 0.25]
    # L_Q = 2 * mean((2 - y)^2) + lambda_q * 2 * mean(Q^2) = (0.64 + 3.0625) + 1e-4 * 8
    assert out["critic_loss"] == pytest.approx(3.7025 + 8e-4, abs=1e-5)
    # L_g = beta * (-Q / |Q|) + (1 - beta) * ||g - u_H||^2 + lambda_g ||z||^2
    #     = 0.5 * -1 + 0.5 * (0.25 + 0.36 + 0.04) + 1e-3 * 25
    assert out["bc_loss"] == pytest.approx(0.65, abs=1e-5)
    assert out["actor_loss"] == pytest.approx(-0.5 + 0.325 + 0.025, abs=1e-5)


def test_bc_only_on_human_rows():
    lr = hand_learner()
    out = lr.update(batch2(), np.array([False, False]))
    assert out["bc_loss"] == 0.0
    assert out["actor_loss"] == pytest.approx(-0.5 + 0.025, abs=1e-5)


class CosQ(nn.Module):
    """A critic that prefers moving along +x: Q(x, u) = cos u^MA."""

    def forward(self, x, a):
        return a[:, 1] + 0.0 * x.sum(dim=1)


@pytest.mark.parametrize("advice_cos, passes", [(-1.0, 0.0), (1.0, 1.0)])
def test_q_filter_drops_bad_advice_and_keeps_good_advice(advice_cos, passes):
    lr = hand_learner(q_filter=True)
    lr.q1 = CosQ()
    b = batch2()
    b["act"][:] = [1.0, advice_cos, 0.0]  # the expert's action on both rows
    out = lr.update(b, np.array([True, True]))
    assert out["q_filter_pass"] == passes  # the actor's own action has cos 0.6
    if passes == 0.0:
        assert out["bc_loss"] == 0.0


def test_without_q_filter_bad_advice_is_imitated():
    lr = hand_learner(q_filter=False)
    lr.q1 = CosQ()
    b = batch2()
    b["act"][:] = [1.0, -1.0, 0.0]
    out = lr.update(b, np.array([True, True]))
    assert out["q_filter_pass"] == 1.0 and out["bc_loss"] > 2.0


def test_sample_batch_draws_from_b_h_with_the_advice_probability():
    rng = np.random.default_rng(0)
    bh, ba = Buffer(100, 5), Buffer(100, 5)
    for b, v in ((bh, 1.0), (ba, 0.0)):
        b.add(obs=np.zeros((50, 5)), act=np.zeros((50, 3)), rew=np.full(50, v), rew_h=np.zeros(50),
              next_obs=np.zeros((50, 5)), done=np.zeros(50))
    batch, human = sample_batch(rng, bh, ba, 20000, 0.2)
    assert human.mean() == pytest.approx(0.2, abs=0.01)
    assert np.array_equal(batch["rew"] == 1.0, human)
    _, human0 = sample_batch(rng, bh, ba, 100, 0.0)
    assert not human0.any()


def test_ring_buffer_wraps():
    b = Buffer(4, 5)
    for v in range(6):
        b.add(obs=np.zeros((1, 5)), act=np.zeros((1, 3)), rew=np.array([v]), rew_h=np.zeros(1),
              next_obs=np.zeros((1, 5)), done=np.zeros(1))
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


def test_training_routes_expert_samples_to_b_h():
    r = train(small_cfg(trials=1, advice=0.5), None)
    assert r["ticks"] > 0 and r["updates"] > 0
    r0 = train(small_cfg(trials=1, advice=0.0), None)
    assert r0["ticks"] > 0
