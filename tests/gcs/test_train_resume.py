"""``cuas train --resume DIR``: ``--trials N`` extends the run, every other training flag is refused,
and a finished run says there is nothing to do (no rate). The real ``cuas`` command in subprocesses."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import torch

pytestmark = pytest.mark.integration

_EXE = Path(sys.executable).with_name("cuas")
CUAS = [str(_EXE)] if _EXE.exists() else [sys.executable, "-m", "gcs"]

SMALL_YAML = """
description: a quick trial for tests
allies: {count: [2, 2], spawn_radius_m: [0.0, 50.0]}
enemies: {count: [1, 1], spawn_distance_m: [300.0, 400.0], speed_m_s: [3.0, 3.0]}
"""


def cuas(*args):
    env = dict(os.environ, PYTHONWARNINGS="ignore")
    return subprocess.run([*CUAS, *map(str, args)], capture_output=True, text=True, env=env, timeout=300)


def fast(scenario):
    return ["--link", "inproc", "--observation", "truth", "--learning-starts", 0, "--scenario", scenario]


def files(d: Path) -> dict[str, bytes]:
    """Every file of the run directory, by its path in it (to compare before and after)."""
    return {str(p.relative_to(d)): p.read_bytes() for p in sorted(d.rglob("*")) if p.is_file()}


def one_line(stderr: str) -> str:
    lines = [x for x in stderr.splitlines() if x.strip()]
    assert len(lines) == 1 and "Traceback" not in stderr, stderr
    return lines[0]


def metrics(d: Path) -> list[str]:
    """metrics.csv without its wall-time column (which differs from run to run)."""
    return [row.rsplit(",", 1)[0] for row in (d / "metrics.csv").read_text().splitlines()]


@pytest.fixture(scope="module")
def scenario(tmp_path_factory):
    path = tmp_path_factory.mktemp("scenario") / "small.yaml"
    path.write_text(SMALL_YAML)
    return path


@pytest.fixture(scope="module")
def trained(tmp_path_factory, scenario):
    """A finished two-trial training (copy it before changing it)."""
    out = tmp_path_factory.mktemp("train") / "run"
    r = cuas("train", "--trials", 2, "--seed", 5, "--out", out, "--no-progress", *fast(scenario))
    assert r.returncode == 0, r.stderr
    return out


@pytest.fixture
def run_dir(trained, tmp_path):
    d = tmp_path / "run"
    shutil.copytree(trained, d)
    return d


@pytest.mark.slow  # three trainings; the README tour extends a run in the default tier
def test_resume_with_more_trials_plays_exactly_the_new_ones(run_dir, scenario, tmp_path):
    r = cuas("train", "--resume", run_dir, "--trials", 3, "--no-progress", "--json")
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    assert summary["trials"] == 3 and summary["trials_session"] == 1
    assert 0 < summary["ticks_session"] < summary["ticks"]
    assert summary["ticks_per_s"] == pytest.approx(summary["ticks_session"] / summary["wall_s"])
    rows = metrics(run_dir)
    assert [row.split(",")[0] for row in rows[1:]] == ["1", "2", "3"]
    ck = torch.load(run_dir / "last.pt", weights_only=False)
    assert ck["trials_done"] == 3 and ck["config"]["trials"] == 3
    assert "trials: 3\n" in (run_dir / "config.yaml").read_text()
    # the same trials as a run of three from the start (same seeds, same draws; the epsilon schedule as saved)
    whole = tmp_path / "whole"
    r = cuas("train", "--trials", 3, "--seed", 5, "--out", whole, "--no-progress", *fast(scenario))
    assert r.returncode == 0, r.stderr
    assert rows == metrics(whole)


def test_resume_of_a_finished_run_has_nothing_to_do(run_dir):
    before = files(run_dir)
    for extra in ([], ["--trials", 2], ["--out", run_dir]):
        r = cuas("train", "--resume", run_dir, "--no-progress", *extra)
        assert r.returncode == 0, r.stderr
        assert r.stdout.strip() == f"nothing to do: {run_dir} has finished its 2 trials; --trials M to extend it"
        assert "ticks/s" not in r.stdout + r.stderr
    r = cuas("train", "--resume", run_dir, "--json")
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    assert summary["trials"] == 2 and summary["trials_session"] == 0 and summary["ticks_per_s"] is None
    assert "nothing to do" in r.stderr
    assert files(run_dir) == before


@pytest.mark.parametrize(
    "args, named",
    [
        (["--lr-actor", "0.1"], "--lr-actor"),
        (["--trials", "5", "--lr-actor", "0.1", "--seed", "3"], "--seed, --lr-actor"),
        (["--config", "CONFIG", "--no-q-filter"], "--config, --q-filter"),
    ],
)
def test_resume_refuses_every_other_training_flag(run_dir, tmp_path, args, named):
    config = tmp_path / "c.yaml"
    config.write_text("trials: 5\n")
    before = files(run_dir)
    r = cuas("train", "--resume", run_dir, "--no-progress", *[str(config) if a == "CONFIG" else a for a in args])
    assert r.returncode == 2
    line = one_line(r.stderr)
    assert f"--resume {run_dir} continues the saved configuration; {named} cannot change" in line
    assert "only --trials extends the run" in line and "--trials," not in line
    assert files(run_dir) == before


def test_resume_cannot_shorten_a_run(run_dir):
    before = files(run_dir)
    r = cuas("train", "--resume", run_dir, "--trials", 1, "--no-progress")
    assert r.returncode == 2
    line = one_line(r.stderr)
    assert "--trials 1" in line and "played 2 trials" in line
    assert files(run_dir) == before


def test_train_help_says_what_resume_honours():
    r = cuas("train", "--help")
    assert r.returncode == 0, r.stderr
    text = " ".join(r.stdout.split())
    assert "--trials N, to extend the run" in text and "saved" in text
