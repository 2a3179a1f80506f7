"""``cuas train`` and ``cuas eval`` in a subprocess: a few trials, the files, the JSON, bad input."""

import json
import os
import subprocess
import sys
from dataclasses import dataclass

import pytest
import torch

CUAS = [sys.executable, "-m", "gcs"]
FAST = ["--link", "inproc", "--observation", "truth", "--learning-starts", "50", "--no-progress"]


def cuas(*args, cwd=None):
    """``cuas ARGS`` in a subprocess (the smoke tests)."""
    env = dict(os.environ, PYTHONWARNINGS="ignore")
    return subprocess.run([*CUAS, *map(str, args)], capture_output=True, text=True, cwd=cwd, env=env, timeout=300)


@dataclass
class Result:
    returncode: int
    stdout: str
    stderr: str


@pytest.fixture
def cuas_here(capsys):
    """``cuas ARGS`` through ``gcs.cli.main`` in this process (same code path, no start-up cost)."""
    from gcs.cli import main

    def call(*args):
        capsys.readouterr()
        try:
            rc = main([str(a) for a in args])
        except SystemExit as exc:  # argparse errors
            rc = exc.code
        out, err = capsys.readouterr()
        return Result(rc, out, err)

    return call


SMALL_YAML = """
description: a quick trial for tests
allies: {count: [2, 2], spawn_radius_m: [0.0, 50.0]}
enemies: {count: [1, 1], spawn_distance_m: [300.0, 400.0], speed_m_s: [3.0, 3.0]}
"""


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("train") / "run"
    r = cuas("train", "--trials", 2, "--checkpoint-every", 1, "--seed", 1, "--out", out, "--json", *FAST)
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    assert summary["trials"] == 2 and summary["ticks"] > 0
    return out


def test_train_writes_config_metrics_and_checkpoints(run_dir):
    for name in (
        "config.yaml",
        "metrics.csv",
        "metrics.jsonl",
        "updates.jsonl",
        "last.pt",
        "policy.pt",
        "checkpoints/trial_000001.pt",
        "checkpoints/trial_000002.pt",
    ):
        assert (run_dir / name).is_file(), name
    rows = (run_dir / "metrics.csv").read_text().splitlines()
    assert rows[0].startswith("trial,seed,outcome") and len(rows) == 3
    ck = torch.load(run_dir / "last.pt", weights_only=False)
    assert ck["config"]["trials"] == 2 and "actor" in ck and ck["trials_done"] == 2


def test_eval_json_of_a_trained_policy(run_dir):
    r = cuas(
        "eval", "--policy", run_dir / "policy.pt", "--episodes", 2, "--observation", "truth", "--json", "--no-progress"
    )
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    assert set(res) == {"episodes", "success_rate", "success_std", "defeats", "timeouts", "mean_steps"}
    assert res["episodes"] == 2


def test_eval_heuristic_threat_on_tracks():
    r = cuas("eval", "--tactic", "threat", "--policy", "heuristic", "--episodes", 1, "--json", "--no-progress")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["success_rate"] == 1.0


def test_resume_continues_without_losing_or_repeating_a_trial(cuas_here, tmp_path):
    small = tmp_path / "small.yaml"
    small.write_text(SMALL_YAML)
    FAST = [
        "--link",
        "inproc",
        "--observation",
        "truth",
        "--learning-starts",
        "50",
        "--no-progress",
        "--scenario",
        small,
    ]
    out = tmp_path / "run"
    r = cuas_here("train", "--trials", 3, "--checkpoint-every", 2, "--seed", 2, "--out", out, *FAST)
    assert r.returncode == 0, r.stderr
    full = (out / "metrics.csv").read_text().splitlines()
    # simulate a crash after trial 3 but before its checkpoint: roll last.pt back to trial 2
    ck = torch.load(out / "last.pt", weights_only=False)
    assert ck["trials_done"] == 3
    r2 = tmp_path / "run2"
    r = cuas_here("train", "--trials", 2, "--checkpoint-every", 2, "--seed", 2, "--out", r2, *FAST)
    assert r.returncode == 0, r.stderr
    ck2 = torch.load(r2 / "last.pt", weights_only=False)
    ck2["config"]["trials"] = 3
    torch.save(ck2, r2 / "last.pt")
    with open(r2 / "metrics.csv", "a") as f:  # a half-finished trial 3 that the crash left behind
        f.write("3,garbage\n")
    r = cuas_here("train", "--resume", r2, "--no-progress", "--json")
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout.strip().splitlines()[-1])
    assert 0 < summary["ticks_session"] < summary["ticks"]  # this session played trial 3 only
    assert summary["ticks_per_s"] == pytest.approx(summary["ticks_session"] / summary["wall_s"])
    resumed = (r2 / "metrics.csv").read_text().splitlines()
    assert [row.split(",")[0] for row in resumed[1:]] == ["1", "2", "3"]
    strip = lambda rows: [",".join(x.split(",")[:-1]) for x in rows]  # noqa: E731 (wall time differs)
    assert strip(resumed) == strip(full)


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--advice", "1.5"], "advice"),
        (["--expert", "missing.pt"], "missing.pt"),
        (["--expert", "bogus"], "bogus"),
        (["--scenario", "nope"], "nope"),
        (["--config", "missing.yaml"], "missing.yaml"),
    ],
)
def test_train_bad_input_one_line_exit_2_no_run_dir(cuas_here, tmp_path, args, needle):
    out = tmp_path / "run"
    r = cuas_here("train", "--trials", 1, "--out", out, *FAST, *args)
    assert r.returncode == 2
    lines = [x for x in r.stderr.splitlines() if x.strip()]
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in r.stderr
    assert not out.exists()


def test_train_incompatible_expert_checkpoint(cuas_here, tmp_path):
    bad = tmp_path / "bad.pt"
    torch.save({"format": "hitl-cuas/drone-layer/1", "config": {"hidden": [8]}, "actor": {"x": torch.zeros(1)}}, bad)
    out = tmp_path / "run"
    r = cuas_here("train", "--trials", 1, "--out", out, "--expert", bad, *FAST)
    assert r.returncode == 2 and "incompatible" in r.stderr and not out.exists()


def test_resume_without_checkpoint_and_eval_bad_policy(cuas_here, tmp_path):
    (tmp_path / "empty").mkdir()
    r = cuas_here("train", "--resume", tmp_path / "empty", "--no-progress")
    assert r.returncode == 2 and "last.pt" in r.stderr
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a checkpoint")
    for policy in ("missing.pt", junk):
        r = cuas_here("eval", "--policy", policy, "--episodes", 1, "--no-progress")
        assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1


def test_train_refuses_a_non_empty_out_dir(cuas_here, tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "x").write_text("keep me")
    r = cuas_here("train", "--trials", 1, "--out", out, *FAST)
    assert r.returncode == 2 and (out / "x").read_text() == "keep me"


def test_resume_from_a_policy_file_is_refused(cuas_here, run_dir, tmp_path):
    import shutil

    d = tmp_path / "r"
    d.mkdir()
    shutil.copy(run_dir / "policy.pt", d / "last.pt")  # a policy file, not a training checkpoint
    r = cuas_here("train", "--resume", d, "--no-progress")
    assert r.returncode == 2 and "complete training checkpoint" in r.stderr


def test_train_the_tactics_layer_then_fly_it_in_eval(cuas_here, tmp_path):
    """``cuas train --layer tactics`` writes the drone layer's kind of run directory with
    ``tactics.pt``; ``cuas eval --tactic learned --tactic-policy`` flies it."""
    sc = tmp_path / "small.yaml"
    sc.write_text(SMALL_YAML)
    out = tmp_path / "tactics"
    r = cuas_here("train", "--layer", "tactics", "--scenario", sc, "--trials", 2, "--learning-starts", 5,
                  "--checkpoint-every", 1, "--out", out, "--json", "--no-progress")  # fmt: skip
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    assert summary["trials"] == 2 and summary["updates"] > 0
    assert (out / "tactics.pt").exists() and (out / "checkpoints" / "trial_000001.pt").exists()
    rows = [json.loads(x) for x in (out / "metrics.jsonl").read_text().splitlines()]
    assert [x["trial"] for x in rows] == [1, 2] and rows[-1]["b_h"] + rows[-1]["b_a"] > 0
    r = cuas_here("eval", "--tactic", "learned", "--tactic-policy", out / "tactics.pt", "--scenario", sc,
                  "--episodes", 2, "--json", "--no-progress")  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["episodes"] == 2
    r = cuas_here("train", "--layer", "tactics", "--resume", out, "--no-progress")
    assert r.returncode == 0 and "2 trials" in r.stdout  # finished: nothing left to play


@pytest.mark.parametrize(
    "args, needle",
    [
        (["train", "--layer", "tactics", "--reward", "paper"], "--reward: not a knob of the tactics layer"),
        (["train", "--drone-policy", "heuristic"], "--drone-policy: not a knob of the drone layer"),
        (["train", "--layer", "tactics", "--expert", "nobody"], "expert 'nobody'"),
        (["eval", "--tactic", "threat", "--tactic-policy", "x.pt"], "only with --tactic learned"),
        (["eval", "--tactic", "learned", "--tactic-policy", "missing.pt"], "missing.pt: no such file"),
    ],
)
def test_tactics_layer_bad_input_is_one_line(cuas_here, tmp_path, args, needle):
    out = tmp_path / "run"
    extra = ["--out", out] if args[0] == "train" else ["--episodes", 1]
    r = cuas_here(*args, *extra, "--no-progress")
    lines = [x for x in r.stderr.splitlines() if x.strip()]
    assert r.returncode == 2 and len(lines) == 1 and needle in lines[0], r.stderr
    assert not out.exists()


def test_eval_refuses_a_drone_layer_checkpoint_as_tactics(cuas_here, run_dir):
    r = cuas_here("eval", "--tactic", "learned", "--tactic-policy", run_dir / "policy.pt", "--episodes", 1)
    assert r.returncode == 2 and "not a tactics checkpoint" in r.stderr
