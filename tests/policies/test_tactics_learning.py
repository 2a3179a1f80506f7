"""The tactics layer's training (``policies.tactics_learning``): the loss, the buffers, resume."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from policies.tactics_learning import PairBuffer, TacticsConfig, tactics_loss, train_tactics
from policies.tactics_net import N_FEATURES, PAIR_FEATURES, PairScorer, load_tactics

ROOT = Path(__file__).resolve().parents[2]


def _batch(k=3, advised_action=2, seed=0):
    rng = np.random.default_rng(seed)
    b = PairBuffer(4, 4)
    for i in range(2):
        f = rng.normal(size=(k, N_FEATURES)).astype(np.float32)
        b.add(f, advised_action if i == 0 else 0, 0.5, rng.normal(size=(2, N_FEATURES)).astype(np.float32), False, 5)
    return b.batch(np.array([0, 1]))


def test_the_bc_term_moves_the_advised_rows_score_up_among_its_tracks():
    """beta * CE(softmax_j Q(s, j), a) on the advised row only: its gradient step raises the
    advised track's share of the row's softmax, and the unadvised row has no BC gradient."""
    torch.manual_seed(0)
    net, target = PairScorer(), PairScorer()
    b = _batch()
    advised = torch.tensor([True, False])

    def bc_grad(beta):
        net.zero_grad()
        loss, info = tactics_loss(net, target, b, advised, TacticsConfig(beta=beta))
        loss.backward()
        return [p.grad.clone() for p in net.parameters()], info

    g1, info = bc_grad(1.0)
    g0, _ = bc_grad(0.0)
    assert info["bc_loss"] > 0
    prob = lambda: torch.softmax(net(b["x"][0])[:3], 0)[2].item()  # noqa: E731
    before = prob()
    with torch.no_grad():
        for p, a, z in zip(net.parameters(), g1, g0, strict=True):
            p -= 0.05 * (a - z)  # a step along the BC term's gradient alone
    assert prob() > before
    # no advised row: no BC term at all
    _, info = tactics_loss(net, target, b, torch.tensor([False, False]), TacticsConfig())
    assert info["bc_loss"] == 0.0


def test_a_sample_with_more_tracks_than_k_max_keeps_the_one_taken_and_the_nearest():
    b = PairBuffer(2, 3)
    f = np.zeros((6, N_FEATURES), dtype=np.float32)
    f[:, PAIR_FEATURES.index("range")] = [5.0, 1.0, 4.0, 0.5, 3.0, 2.0]
    f[:, 0] = np.arange(6)  # a tag per track
    b.add(f, 0, 1.0, f[:2], True, 5)  # track 0 taken: the farthest
    assert b.x[0, :, 0].tolist() == [0.0, 3.0, 1.0] and b.a[0] == 0 and b.m[0].all()
    assert b.m2[0].tolist() == [True, True, False]
    state = b.state()
    c = PairBuffer.of(state)
    assert np.array_equal(c.x[:1], b.x[:1]) and len(c) == 1


def _rows(path):
    rows = [json.loads(s) for s in Path(path).read_text().splitlines() if s.strip()]
    for r in rows:
        r.pop("wall_s")
    return rows


@pytest.mark.slow
def test_a_training_killed_mid_run_resumes_and_plays_the_same_trials(tmp_path):
    """SIGKILL after the first trial's checkpoint; ``resume`` continues from ``last.pt``: the same
    rows and the same scorer as a run that was never stopped."""
    cfg = {"scenario": "default", "trials": 4, "learning_starts": 20, "checkpoint_every": 2}
    code = (
        "import sys, json; from policies.tactics_learning import tactics_config, train_tactics; "
        "train_tactics(tactics_config(json.loads(sys.argv[1])), sys.argv[2])"
    )
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    killed = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-c", code, json.dumps(cfg), str(killed)], env=env)
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and not (killed / "metrics.jsonl").exists():
        time.sleep(0.05)
    while time.monotonic() < deadline and len(_rows(killed / "metrics.jsonl")) < 2 and proc.poll() is None:
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    assert (killed / "last.pt").exists()
    n_before = len(_rows(killed / "metrics.jsonl"))
    assert n_before < 4, "the run finished before it could be killed"
    train_tactics(None, killed, resume=True)
    whole = tmp_path / "whole"
    subprocess.run([sys.executable, "-c", code, json.dumps(cfg), str(whole)], env=env, check=True, timeout=600)
    assert _rows(killed / "metrics.jsonl") == _rows(whole / "metrics.jsonl")
    a, b = load_tactics(killed / "tactics.pt"), load_tactics(whole / "tactics.pt")
    for x, y in zip(a.state_dict().values(), b.state_dict().values(), strict=True):
        assert torch.equal(x, y)
    assert (killed / "checkpoints" / "trial_000002.pt").exists()


def test_a_wrong_expert_or_a_missing_resume_is_a_one_line_error(tmp_path):
    from policies.tactics_learning import tactics_config
    from sim_vehicles.errors import UserError

    with pytest.raises(UserError, match="expert 'human'"):
        tactics_config({"expert": "human"})
    with pytest.raises(UserError, match="no checkpoint"):
        train_tactics(None, tmp_path, resume=True)


def test_a_mixed_training_flies_its_scenarios_in_turn_with_one_scorer(tmp_path):
    cfg = TacticsConfig(trials=3, mix=("saturation",), learning_starts=10, batch_size=8)
    train_tactics(cfg, tmp_path / "mix")
    rows = [json.loads(s) for s in (tmp_path / "mix" / "metrics.jsonl").read_text().splitlines()]
    assert [r["scenario"] for r in rows] == ["decoy-family", "saturation", "decoy-family"]
    assert rows[-1]["updates"] > rows[0]["updates"] > 0  # the same learner across the scenarios
    assert load_tactics(tmp_path / "mix" / "tactics.pt") is not None


def test_a_mix_that_does_not_load_changes_nothing(tmp_path):
    from sim_vehicles.errors import UserError

    with pytest.raises(UserError, match="scenario 'nowhere'"):
        train_tactics(TacticsConfig(trials=1, mix=("nowhere",)), tmp_path / "mix")
    assert not (tmp_path / "mix").exists()
