"""Live HITL training in the station (``gcs.app.learning``): the operator's advice reaches the learner
with its source, the trial store holds the same rows, and an export gives them back to ``cuas train``."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from gcs.app.learning import LiveLearning, learn_config
from gcs.app.station import Crew
from gcs.store import TrialStore
from policies.demonstrations import load_demonstrations
from policies.training import prepare
from policies.training_run import TrainingRun
from sim_vehicles.inproc import InprocLink
from sim_vehicles.scenario import load_scenario
from tests.gcs._live import scripted_station

R_H_SCALE = 0.25


def live_trial(tmp_path, script: str, *, max_ticks: int, seed: int = 3, **knobs):
    """One trial of a station learning live over the in-process link, recorded; returns its learner."""
    sc = load_scenario("default")
    link = InprocLink(sc)
    cfg = learn_config(
        None,
        {"r_h_scale": R_H_SCALE, "phi_h": 0.0, "reward_advice": 0.0, **knobs},
        scenario="default",
        tactic="closest",
    )
    learning = LiveLearning(cfg, tmp_path / "learn", scenario=sc)
    crew = Crew(link, sc, tactic="closest", learned=learning.policy, expert=learning.expert)
    station = scripted_station(link, crew, script, record=str(tmp_path / "rec"), max_ticks=max_ticks, learning=learning)
    try:
        res = station.run_trial(seed)
    finally:
        station.close()
        link.close()
    return learning, res


def buffer_rows(buf) -> dict[str, np.ndarray]:
    return {k: getattr(buf, k)[: len(buf)].copy() for k in buf.FIELDS}


def test_an_operator_reward_reaches_the_critic_target(tmp_path):
    # no update during the trial (learning_starts), so the rows are as routed; reward advice on
    # every drone with a target at tick 150, while drone 1 is flown by the operator (B_H)
    learning, _ = live_trial(tmp_path, "@140 intercept 1\n@150 reward all +1\n", max_ticks=160, learning_starts=10**6)
    with TrialStore(tmp_path / "rec") as store:
        got = store.samples(store.trials()[-1].id)
    advised = got.reward_h != 0
    assert advised.any() and set(got.tick[advised].tolist()) == {150}
    assert np.all(got.reward_h[advised] == 1.0)
    run = learning.run
    b_h, b_a = buffer_rows(run.b_h), buffer_rows(run.b_a)
    # the rows with r_H are in the buffer their source says, with r_H = r_h_scale * (+1)
    in_h = np.flatnonzero(b_h["rew_h"] != 0)
    in_a = np.flatnonzero(b_a["rew_h"] != 0)
    assert np.all(b_h["rew_h"][in_h] == np.float32(R_H_SCALE)) and np.all(b_a["rew_h"][in_a] == np.float32(R_H_SCALE))
    assert len(in_h) == np.count_nonzero(advised & (got.source != "ai"))
    assert len(in_a) == np.count_nonzero(advised & (got.source == "ai"))
    assert len(in_h) >= 1  # drone 1, the operator's, had a target then
    # the critic target of those rows carries r_H exactly, and an update on them moves the critic
    batch = {k: b_h[k][in_h] for k in b_h}
    zeroed = {**batch, "rew_h": np.zeros_like(batch["rew_h"])}
    y, y0 = run.learner.critic_target(batch), run.learner.critic_target(zeroed)
    np.testing.assert_allclose(y - y0, R_H_SCALE, rtol=0, atol=1e-6)
    # the update on those rows uses that target: its critic loss is the loss against y, not y0
    lr = run.learner
    with torch.no_grad():
        x, u = torch.as_tensor(batch["obs"]), torch.as_tensor(batch["act"])
        q1, q2 = lr.q1(x, u).numpy(), lr.q2(x, u).numpy()

    def loss(target):
        reg = lr.cfg.lambda_q * (np.mean(q1 * q1) + np.mean(q2 * q2))
        return np.mean((q1 - target) ** 2) + np.mean((q2 - target) ** 2) + reg

    assert abs(loss(y) - loss(y0)) > 1e-3
    before = lr.state()
    got = lr.update(batch, np.ones(len(in_h), dtype=bool))["critic_loss"]
    np.testing.assert_allclose(got, loss(y), rtol=1e-4)
    lr.load(before)
    np.testing.assert_allclose(lr.update(zeroed, np.ones(len(in_h), dtype=bool))["critic_loss"], loss(y0), rtol=1e-4)


def test_a_live_trial_exported_gives_the_learner_the_rows_it_saw_live(tmp_path):
    # a demonstration of the whole trial: the operator flies drone 1 in and rewards every drone twice
    learning, res = live_trial(
        tmp_path,
        "@1 demo start\n   intercept 1\n@40 reward all +1\n@41 reward all -1\n",
        max_ticks=200,
        learning_starts=10**6,
    )
    live_h = buffer_rows(learning.run.b_h)
    assert len(learning.run.b_h) > 0
    demos = tmp_path / "demos.npz"
    with TrialStore(tmp_path / "rec") as store:
        n = store.export_demonstrations(demos)
        samples = store.samples(res.trial_id)
    assert n == len(learning.run.b_h)  # the operator's samples are B_H (the pseudo-human never flew: phi_h 0)
    assert set(samples.source[samples.reward_h != 0].tolist()) <= {"ai", "operator"}
    loaded = load_demonstrations(demos)
    assert set(loaded.source.tolist()) == {"operator"}
    assert sorted(set(loaded.reward_h.tolist())) == [-1.0, 0.0, 1.0]  # the operator's advice, as given
    assert sorted(set(live_h["rew_h"].tolist())) == [-R_H_SCALE, 0.0, R_H_SCALE]  # and as learned
    # cuas train --demonstrations: the same rows into a fresh B_H, r_H scaled as live
    cfg = learn_config(
        None, {"r_h_scale": R_H_SCALE, "demonstrations": str(demos)}, scenario="default", tactic="closest"
    )
    _, device, _, demo_samples = prepare(cfg)
    offline = TrainingRun(cfg, device, demo_samples, None)
    off_h = buffer_rows(offline.b_h)
    assert len(offline.b_h) == len(learning.run.b_h)
    for k in live_h:
        np.testing.assert_array_equal(off_h[k], live_h[k], err_msg=k)


@pytest.mark.parametrize("text", ["scenario: default\n", "trials: 5\n"])
def test_the_learner_config_cannot_set_what_the_station_decides(tmp_path, text):
    from sim_vehicles.errors import UserError

    f = tmp_path / "c.yaml"
    f.write_text(text)
    with pytest.raises(UserError, match="the station decides"):
        learn_config(str(f), {}, scenario="default", tactic="closest")


def test_source_tags_of_the_flown_drones(tmp_path):
    """The operator's intercept makes drone 1's samples ``operator`` once its target is in range."""
    learning, res = live_trial(tmp_path, "@1 intercept 1 800\n", max_ticks=250, learning_starts=10**6)
    with TrialStore(tmp_path / "rec") as store:
        got = store.samples(res.trial_id)
    d1 = got.drone == 0
    assert (got.source[d1] == "operator").any() and (got.source[~d1] != "operator").all()
    assert (got.source[d1] == "ai").any()  # farther out than 800 m the AI flies it


SMALL_YAML = """
description: a quick trial for tests
allies: {count: [3, 3], spawn_radius_m: [0.0, 50.0]}
enemies: {count: [2, 2], spawn_distance_m: [600.0, 800.0], speed_m_s: [3.0, 3.0]}
"""


@pytest.mark.integration
def test_a_killed_live_training_resumes_from_its_last_trial(tmp_path):
    """SIGKILL a recording ``cuas run --learn`` in its third trial: ``--resume`` goes on from the
    last finished trial with B_H, B_A and the counters of ``last.pt``, and the seeds after it."""
    import os
    import signal
    import subprocess
    import sys
    import time

    exe = [str(Path(sys.executable).with_name("cuas"))]
    (tmp_path / "small.yaml").write_text(SMALL_YAML)
    learn = tmp_path / "learn"
    cfg = tmp_path / "k.yaml"
    cfg.write_text("learning_starts: 0\nphi_h: 0.5\n")
    base = [*exe, "run", "--scenario", tmp_path / "small.yaml", "--learn", learn]
    base += ["--script", "teach-intercept", "--record", tmp_path / "rec", "--quiet", "--seed", 7]
    env = dict(os.environ, PYTHONWARNINGS="ignore")
    first = [*map(str, base), "--learn-config", str(cfg), "--episodes", "50"]
    proc = subprocess.Popen(first, env=env, stdout=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline and proc.poll() is None:
            rows = (learn / "metrics.jsonl").read_text().splitlines() if (learn / "metrics.jsonl").exists() else []
            if len(rows) >= 3:  # a trial's row comes before its last.pt: two trials are in last.pt by now
                break
            time.sleep(0.05)
        assert proc.poll() is None, "the training ended before it could be killed"
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    saved = torch.load(learn / "last.pt", map_location="cpu", weights_only=False)
    done = saved["trials_done"]
    assert done >= 2 and len((learn / "metrics.jsonl").read_text().splitlines()) >= done
    assert saved["b_h"]["size"] > 0 and saved["b_a"]["size"] > 0  # the operator's and the AI's samples
    res = subprocess.run(
        [*map(str, base), "--resume", "--episodes", "1", "--json"], env=env, capture_output=True, text=True, timeout=240
    )
    assert res.returncode == 0, res.stderr
    assert json.loads(res.stdout)["seed"] == 7 + done  # the seeds after the trials played
    after = torch.load(learn / "last.pt", map_location="cpu", weights_only=False)
    assert after["trials_done"] == done + 1
    assert after["ticks_total"] > saved["ticks_total"] and after["updates"] > saved["updates"]
    assert after["b_a"]["size"] >= saved["b_a"]["size"] and after["b_h"]["size"] >= saved["b_h"]["size"]
    rows = [json.loads(x) for x in (learn / "metrics.jsonl").read_text().splitlines()]
    assert [r["trial"] for r in rows] == list(range(1, done + 2))  # the killed trial's row is gone
