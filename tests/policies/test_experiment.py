"""``cuas experiment``: a micro sweep end to end, resume, Ray, the in-process operator, bad flags."""

from __future__ import annotations

import dataclasses
import io
import json
import subprocess
import sys

import numpy as np
import pytest

from policies import experiment as E
from policies import experiment_plan as EP
from policies.jobs import InlineExecutor, make_executor, sum_wall
from sim_vehicles.errors import UserError

# One advice pair x 1 run x 4 trials, 2 checkpoints x 1 test configuration x 1 episode, one attack.
MICRO = dataclasses.replace(
    EP.PROFILES["smoke"],
    name="micro",
    test_configs=("fast",),
    attacks=("decoy-ai",),
)


def cuas(*args, timeout=120):
    return subprocess.run(
        [sys.executable, "-m", "gcs", "experiment", *args], capture_output=True, text=True, timeout=timeout
    )


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep")
    log = io.StringIO()
    ran: list[str] = []
    figures = E.run_sweep(MICRO, out, InlineExecutor(), stream=log, on_result=lambda j, r: ran.append(j["key"]))
    return out, figures, log.getvalue(), ran


def test_micro_sweep_writes_every_output(swept):
    out, f, log, ran = swept
    jobs = EP.plan(MICRO, out)
    assert sorted(ran) == sorted(j["key"] for j in jobs) and f["complete"]
    assert {j["kind"] for j in jobs} == {"train", "eval", "episodes"}
    # the figures: one curve per advice level, points at every checkpoint, mean and std per test configuration
    assert set(f["curves"]) == {"0", "0.2"}
    for c in f["curves"].values():
        assert c["trials"] == [2, 4]
        assert len(c["fast"]["mean"]) == 2 and all(0.0 <= m <= 1.0 for m in c["pooled"]["mean"])
    assert set(f["claims"]) >= {"d", "e"} and f["claims"]["e"]["success_ai"] is not None
    assert "micro" in f["scale"] and "4 trials" in f["scale"]
    on_disk = json.loads((out / "results.json").read_text())
    assert on_disk["curves"] == f["curves"] and on_disk["profile"]["trials"] == 4
    summary = (out / "summary.md").read_text()
    assert "| advice |" in summary and "Scale:" in summary
    for png in ("fig4_advice_20.png", "advice_levels.png", "advice_levels_by_test.png", "fig6_decoy_ai.png"):
        data = (out / "plots" / png).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) < 300_000
    # the progress display: runs done and an ETA on every line
    lines = [line for line in log.splitlines() if line.startswith("[")]
    assert len(lines) == len(jobs) + 1 and "runs 2/2" in lines[-1] and "ETA" in lines[-1]
    # checkpoints of every run, result files of every job
    assert (out / "runs" / "a0.2-r0" / "checkpoints" / "trial_000004.pt").exists()
    assert len(list((out / "jobs").glob("*.json"))) == len(jobs)


def test_resume_skips_finished_jobs(swept):
    out, f, _, _ = swept
    (out / "jobs" / "eval-a0-r0-t000002-fast.json").unlink()
    (out / "jobs" / "train-a0.2-r0.json").unlink()  # its run directory (last.pt) stays: the run resumes
    ran: list[str] = []
    f2 = E.run_sweep(
        MICRO, out, InlineExecutor(), resume=True, stream=None, on_result=lambda j, r: ran.append(j["key"])
    )
    assert sorted(ran) == ["eval-a0-r0-t000002-fast", "train-a0.2-r0"]
    assert f2["complete"] and f2["time"]["jobs_skipped_as_done"] == len(EP.plan(MICRO, out)) - 2
    assert f2["curves"] == f["curves"]  # same seeds, same checkpoints: same figures
    ran.clear()
    E.run_sweep(MICRO, out, InlineExecutor(), resume=True, stream=None, on_result=lambda j, r: ran.append(j["key"]))
    assert ran == []


def test_report_only_rewrites_the_figures(swept, tmp_path):
    out, f, _, _ = swept
    (out / "results.json").unlink()
    g = E.report(MICRO, out)
    assert g["curves"] == f["curves"] and (out / "results.json").exists()
    with pytest.raises(UserError, match="no sweep"):
        E.report(MICRO, tmp_path)


def test_out_dir_rules(swept, tmp_path):
    out = swept[0]
    with pytest.raises(UserError, match="--resume"):
        E.run_sweep(MICRO, out, InlineExecutor(), stream=None)
    other = dataclasses.replace(MICRO, trials=6)
    with pytest.raises(UserError, match="another scale"):
        E.run_sweep(other, out, InlineExecutor(), resume=True, stream=None)
    (tmp_path / "x").mkdir()
    (tmp_path / "x" / "file").write_text("not a sweep")
    with pytest.raises(UserError, match="no sweep"):
        E.run_sweep(MICRO, tmp_path / "x", InlineExecutor(), resume=True, stream=None)


def test_profiles_scale():
    paper, quick = EP.PROFILES["paper"], EP.PROFILES["quick"]
    assert paper.advice == (0.0, 0.1, 0.2, 1.0) and paper.runs == 10 and paper.trials == 1000
    assert paper.checkpoint_every == 10 and paper.eval_episodes == 10 and len(paper.checkpoint_trials()) == 100
    assert quick.advice == paper.advice and quick.trials < paper.trials
    assert "quick" in quick.describe() and "3 runs" in quick.describe()
    with pytest.raises(UserError, match="--profile"):
        EP.get_profile("nope")
    fast = EP.test_scenario("fast")
    assert fast.enemies.speed_m_s == (6.0, 9.0) and EP.test_scenario("crowded").enemies.count == (6, 10)


def test_sum_wall_adds_resumed_segments():
    rows = [{"wall_s": 1.0}, {"wall_s": 2.0}, {"wall_s": 0.5}, {"wall_s": 1.5}]
    assert sum_wall(rows) == 3.5


def test_script_operator_drives_the_supervisor():
    from policies.script_operator import ScriptOperator
    from policies.supervision import Source, Supervisor
    from policies.tracks import TrackArrays
    from sim_vehicles.params import WorldParams

    p = WorldParams()
    op = ScriptOperator("decoy-operator", p)
    sup = Supervisor(5)
    allies = np.full((5, 2), 3000.0)
    east = TrackArrays(
        ids=np.array([7, 8]),
        pos_m=np.array([[4300.0, 3000.0], [2450.0, 3000.0]]),
        vel_m_s=np.zeros((2, 2)),
        payload=np.array([3, 1]),
        gcs_controlled=np.zeros(2, bool),
    )
    op.apply(0, 0.0, allies, east, sup)
    assert (sup.orders.target_id == -1).all() and not sup.orders.motion_on.any()  # nothing due before @5
    op.apply(5, 5.0, allies, east, sup)
    assert list(sup.orders.target_id[:2]) == [7, 7]  # "assign 1 bearing 0 45": the track east of the area
    assert sup.orders.motion_on[2] and sup.orders.motion[2, 0] == 0.0  # takeover 3: hold
    assert sup.orders.motion_on[3] and sup.orders.motion[3, 0] == 1.0  # goto 4: full speed
    assert abs(sup.orders.motion[3, 1] - (-np.pi / 2)) < 1e-9  # due south
    rows, src = sup.assignment(np.zeros(5, dtype=np.int64), east.ids)
    assert list(src[:2]) == [Source.OPERATOR, Source.OPERATOR] and rows[0] == 0
    # the designated track disappears: the designation is resolved again (no east track: released)
    west = east.select(np.array([False, True]))
    op.apply(6, 6.0, allies, west, sup)
    assert sup.orders.target_id[0] == -1
    op.apply(900, 900.0, allies, east, sup)  # @900 releases everyone
    assert (sup.orders.target_id == -1).all() and not sup.orders.motion_on.any()


@pytest.mark.slow  # a local Ray cluster's start-up: about a minute of CPU
def test_ray_local_runs_the_same_jobs(tmp_path):
    pytest.importorskip("ray", reason="ray is not installed (pip install 'hitl-cuas[ray]')")
    tiny = dataclasses.replace(MICRO, name="tiny-ray", advice=(0.2,), trials=2, checkpoint_every=2, attacks=())
    ex = make_executor(1, "local")
    assert ex.name == "ray" and ex.slots == 1
    ran: list[str] = []
    f = E.run_sweep(tiny, tmp_path / "ray", ex, stream=None, on_result=lambda j, r: ran.append(j["key"]))
    assert f["complete"] and sorted(ran) == sorted(j["key"] for j in EP.plan(tiny, tmp_path / "ray"))
    assert f["time"]["executor"] == "ray" and f["curves"]["0.2"]["trials"] == [2]


@pytest.mark.integration
def test_bad_flags_exit_2(tmp_path):
    for args, word in (
        (["--profile", "nope", "--out", str(tmp_path / "a")], "--profile"),
        (["--workers", "-1", "--out", str(tmp_path / "b")], "--workers"),
        (["--profile", "smoke"], "--out"),
        (["--workers", "two", "--out", str(tmp_path / "c")], "--workers"),
    ):
        proc = cuas(*args)
        assert proc.returncode == 2, (args, proc.stderr)
        assert word in proc.stderr and "Traceback" not in proc.stderr and len(proc.stderr.strip().splitlines()) <= 2
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("x")
    proc = cuas("--profile", "smoke", "--out", str(tmp_path / "full"))
    assert proc.returncode == 2 and "--resume" in proc.stderr and "Traceback" not in proc.stderr
