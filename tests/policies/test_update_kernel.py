"""The compiled step-3 update (policies.update_kernel) against torch's autograd and Adam: the
gradients of one update, many updates in a row, and checkpoints passed between the two."""

import numpy as np
import pytest
import torch

import policies.learner as learner_mod
from policies.learner import Learner
from policies.train_config import TrainConfig
from policies.training import train
from tests.policies.test_learner import constant_net, random_batches


def pair(**kw) -> tuple[Learner, Learner]:
    """A torch learner and a compiled one with the same parameters."""
    torch.manual_seed(0)
    ref = Learner(TrainConfig(compiled_update=False, **kw), torch.device("cpu"))
    got = Learner(TrainConfig(compiled_update=True, **kw), torch.device("cpu"))
    got.load(ref.state())
    assert got.compiled and not ref.compiled
    return ref, got


def torch_gradients(monkeypatch, ref: Learner, batch) -> dict[str, np.ndarray]:
    """The gradients torch's update steps with (before any clipping), by network group."""
    seen = {}
    step = learner_mod._step

    def spy(opt, vec, params, clip):
        name = "actor" if vec.data_ptr() == ref._actor_vec.data_ptr() else "critic"
        seen[name] = torch.cat([p.grad.reshape(-1) for p in params]).numpy().copy()
        step(opt, vec, params, clip)

    monkeypatch.setattr(learner_mod, "_step", spy)
    out = ref.update(*batch)
    monkeypatch.setattr(learner_mod, "_step", step)
    return seen, out


def close(a, b, rel=1e-4):
    scale = max(float(np.abs(b).max()), 1e-12)
    return float(np.abs(np.asarray(a) - np.asarray(b)).max()) <= rel * scale


@pytest.mark.parametrize(
    "hidden, obs_velocity, q_filter, beta",
    [
        ((64, 64), False, False, 0.5),
        ((16,), True, True, 0.5),
        ((8, 8, 8), False, True, 0.0),
        ((64, 64), False, True, 1.0),
    ],
)
def test_one_update_has_torch_gradients(monkeypatch, hidden, obs_velocity, q_filter, beta):
    ref, got = pair(
        hidden=hidden, obs_velocity=obs_velocity, q_filter=q_filter, beta=beta, policy_delay=1, grad_clip=0.0
    )
    n_obs = 7 if obs_velocity else 5
    for i, (batch, human) in enumerate(random_batches(3, rows=96, seed=2)):
        if obs_velocity:
            batch = {
                k: (np.concatenate([v, v[:, :2]], axis=1) if k in ("obs", "next_obs") else v) for k, v in batch.items()
            }
        assert batch["obs"].shape[1] == n_obs
        want, out_ref = torch_gradients(monkeypatch, ref, (batch, human))
        out = got.update(batch, human)
        assert close(got._grad_critic, want["critic"]), i
        assert close(got._grad_actor, want["actor"]), i
        for k in ("critic_loss", "q", "actor_loss", "bc_loss"):
            assert out[k] == pytest.approx(out_ref[k], rel=1e-5, abs=1e-7), k
        assert out["q_filter_pass"] == out_ref["q_filter_pass"]
        assert close(got._online.flat.numpy(), ref._online.flat.numpy(), 1e-5)


def test_gradient_below_the_direction_clamp(monkeypatch):
    """An actor whose direction outputs are 0: the clamp's branch of the head's gradient."""
    ref, got = pair(hidden=(4,), policy_delay=1, grad_clip=0.0)
    for lr in (ref, got):
        constant_net(lr.actor.net, [0.3, 0.0, 0.0])
    batch = random_batches(1, rows=8)[0]
    want, _ = torch_gradients(monkeypatch, ref, batch)
    got.update(*batch)
    assert np.abs(want["actor"]).max() > 0
    assert close(got._grad_actor, want["actor"])


@pytest.mark.parametrize("clip", [10.0, 0.05, 0.0])
def test_many_updates_follow_torch(clip):
    """40 updates in a row, with every step clipped (0.05), some, or none: the same losses and
    parameters as torch's update to float32 rounding (the runs are started from one Adam state:
    Adam's first steps move every parameter by about lr whatever the size of its gradient, so a
    gradient of 1e-9 rounded to the other sign would be a difference of 2 lr)."""
    ref, got = pair(grad_clip=clip, policy_delay=2)
    batches = random_batches(44, seed=3)
    for b in batches[:4]:
        ref.update(*b)
    got.load(ref.state())
    got.updates = ref.updates
    for b in batches[4:]:
        want, out = ref.update(*b), got.update(*b)
        assert out.keys() == want.keys()
        for k in out:
            assert out[k] == pytest.approx(want[k], rel=1e-4, abs=1e-6, nan_ok=True), (out["update"], k)
    for name in ("_online", "_target"):
        assert close(getattr(got, name).flat.numpy(), getattr(ref, name).flat.numpy(), 1e-4), name


def test_checkpoints_pass_between_the_two():
    """A compiled learner's state has the format and the step counts of a torch learner's, and
    either continues the other's run."""
    ref, got = pair(policy_delay=2)
    batches = random_batches(26, seed=4)
    ref.update(*batches[0])
    got.update(*batches[0])  # a critic step alone: the actor's optimizer has no state yet, as in torch's
    assert got.state()["opt_actor"]["state"] == ref.state()["opt_actor"]["state"] == {}
    for b in batches[1:6]:
        ref.update(*b)
        got.update(*b)
    st_ref, st_got = ref.state(), got.state()
    for name in ("opt_actor", "opt_critic"):
        assert st_got[name]["param_groups"] == st_ref[name]["param_groups"]
        for i, s in st_ref[name]["state"].items():
            for k, v in s.items():
                assert st_got[name]["state"][i][k].shape == v.shape and st_got[name]["state"][i][k].dtype == v.dtype
            assert torch.equal(st_got[name]["state"][i]["step"], s["step"])
    ref2 = Learner(TrainConfig(compiled_update=False, policy_delay=2), torch.device("cpu"))
    ref2.load(st_got)
    ref2.updates = got.updates
    for b in batches[6:]:
        want, out = got.update(*b), ref2.update(*b)
        assert out["critic_loss"] == pytest.approx(want["critic_loss"], rel=1e-4)
    assert close(ref2._online.flat.numpy(), got._online.flat.numpy(), 1e-4)


def test_training_uses_the_compiled_update_and_one_blas_thread():
    from threadpoolctl import threadpool_info

    from policies.update_kernel import blas_threads

    with blas_threads(1):
        assert all(lib["num_threads"] == 1 for lib in threadpool_info() if lib["user_api"] == "blas")
    cfg = TrainConfig(link="inproc", observation="truth", trials=1, learning_starts=100, log_updates=5, seed=1)
    r = train(cfg, None)
    assert r["learner"].compiled and r["updates"] > 0 and len(r["update_log"]) == 5
    assert not Learner(TrainConfig(compiled_update=False), torch.device("cpu")).compiled


def test_a_batch_of_mismatched_rows_is_refused_before_the_pass():
    _, got = pair()
    batch, human = random_batches(1, rows=8)[0]
    before = got._online.flat.clone()
    with pytest.raises(ValueError, match="rows"):
        got.update({**batch, "act": batch["act"][:5]}, human)
    assert torch.equal(got._online.flat, before) and got.updates == 0


def test_the_kernel_switch_decides_the_default(monkeypatch):
    """``CUAS_KERNELS=0`` (or ``off``) makes torch's autograd and Adam the default update, as every
    other kernel's readable form (the default is taken when the learner's module is imported:
    test_kernels.py's training with the switch checks a fresh process)."""
    from policies import update_kernel

    assert TrainConfig().compiled_update is update_kernel.compiled_by_default()  # this process's switch
    for value, want in (("1", True), ("0", False), ("off", False), ("", True)):
        monkeypatch.setenv("CUAS_KERNELS", value)
        assert update_kernel.compiled_by_default() is want
