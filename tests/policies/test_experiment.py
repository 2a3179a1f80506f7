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
from sim_vehicles.config import to_mapping
from sim_vehicles.errors import UserError

# Two arms x 1 run x 4 trials, 2 checkpoints on seen, the last one also on 1 test configuration, two attacks
# (the decoy with the closest-enemy rule and with the shipped learned tactics layer).
MICRO = dataclasses.replace(
    EP.PROFILES["smoke"],
    name="micro",
    arms=("ai", "advice-20"),
    test_configs=("faster",),
    attacks=("decoy-ai", "decoy-ai-learned"),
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
    figures = E.run_sweep(
        MICRO, out, InlineExecutor(), allow_dirty=True, stream=log, on_result=lambda j, r: ran.append(j["key"])
    )
    return out, figures, log.getvalue(), ran


def test_micro_sweep_writes_every_output(swept):
    out, f, log, ran = swept
    jobs = EP.plan(MICRO, out)
    assert sorted(ran) == sorted(j["key"] for j in jobs) and f["complete"]
    assert {j["kind"] for j in jobs} == {"train", "eval", "episodes"}
    # the figures: one curve per arm, points at every checkpoint on seen; finals per test configuration
    assert set(f["curves"]) == {"ai", "advice-20"}
    for c in f["curves"].values():
        assert c["trials"] == [2, 4] and len(c["mean"]) == 2 and all(0.0 <= m <= 1.0 for m in c["mean"])
    for fin in f["final"].values():
        assert set(fin) == {"seen", "faster", "unseen", "auc"} and fin["seen"]["n"] == 1
    # the last checkpoint has its own, larger evaluation on seen and one on each test configuration
    finals = {j["key"]: j["episodes"] for j in jobs if j["kind"] == "eval" and j.get("trial") == 4}
    assert finals == {"eval-ai-r0-t000004-seen": 2, "eval-ai-r0-t000004-faster": 1,
                      "eval-advice-20-r0-t000004-seen": 2, "eval-advice-20-r0-t000004-faster": 1}  # fmt: skip
    assert set(f["comparisons"]) == {"advice-20 - ai"}
    assert f["attacks"]["decoy-ai"]["success_interval"]["n"] == 1
    assert f["attacks"]["decoy-ai-learned"]["success_interval"]["n"] == 1
    assert f["claims"]["e"]["success_ai_learned_tactics"]["n"] == 1
    assert set(f["claims"]) >= {"d", "e"} and f["claims"]["e"]["verdict"] in ("not measured", "inconclusive")
    assert "micro" in f["scale"] and "4 trials" in f["scale"]
    on_disk = json.loads((out / "results.json").read_text())
    assert on_disk["curves"] == f["curves"] and on_disk["profile"]["trials"] == 4
    assert on_disk["code"]["commits_that_ran_jobs"] and on_disk["code"]["sessions"] == 1
    summary = (out / "summary.md").read_text()
    assert "| arm |" in summary and "Scale:" in summary and "## The paper's claims" in summary
    for png in ("fig4_advice_20.png", "arms.png", "finals_by_config.png", "fig6_decoy_ai.png"):
        data = (out / "plots" / png).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) < 300_000
    # the progress display: runs done and an ETA on every line
    lines = [line for line in log.splitlines() if line.startswith("[")]
    assert len(lines) == len(jobs) + 1 and "runs 2/2" in lines[-1] and "ETA" in lines[-1]
    # checkpoints of every run, result files of every job
    assert (out / "runs" / "advice-20-r0" / "checkpoints" / "trial_000004.pt").exists()
    assert len(list((out / "jobs").glob("*.json"))) == len(jobs)


def test_resume_skips_finished_jobs(swept):
    out, f, _, _ = swept
    (out / "jobs" / "eval-ai-r0-t000002-seen.json").unlink()
    (out / "jobs" / "train-advice-20-r0.json").unlink()  # its run directory (last.pt) stays: the run resumes
    ran: list[str] = []
    f2 = E.run_sweep(
        MICRO,
        out,
        InlineExecutor(),
        resume=True,
        allow_dirty=True,
        stream=None,
        on_result=lambda j, r: ran.append(j["key"]),
    )
    assert sorted(ran) == ["eval-ai-r0-t000002-seen", "train-advice-20-r0"]
    assert f2["complete"] and f2["time"]["jobs_skipped_as_done"] == len(EP.plan(MICRO, out)) - 2
    assert f2["curves"] == f["curves"]  # same seeds, same checkpoints: same figures
    ran.clear()
    E.run_sweep(
        MICRO,
        out,
        InlineExecutor(),
        resume=True,
        allow_dirty=True,
        stream=None,
        on_result=lambda j, r: ran.append(j["key"]),
    )
    assert ran == []
    sessions = [json.loads(s) for s in (out / "sessions.jsonl").read_text().splitlines()]
    assert len(sessions) == 3 and all(s["commit"] and "allow_dirty" in s for s in sessions)


def test_report_only_rewrites_the_figures(swept, tmp_path):
    out, f, _, _ = swept
    (out / "results.json").unlink()
    g = E.report(out)  # the profile comes from the sweep's own manifest
    assert g["curves"] == f["curves"] and (out / "results.json").exists() and g["profile"]["name"] == "micro"
    with pytest.raises(UserError, match="no sweep"):
        E.report(tmp_path)


def test_out_dir_rules(swept, tmp_path):
    out = swept[0]
    with pytest.raises(UserError, match="--resume"):
        E.run_sweep(MICRO, out, InlineExecutor(), allow_dirty=True, stream=None)
    other = dataclasses.replace(MICRO, trials=6)
    with pytest.raises(UserError, match="differs in trials"):
        E.run_sweep(other, out, InlineExecutor(), resume=True, allow_dirty=True, stream=None)
    (tmp_path / "x").mkdir()
    (tmp_path / "x" / "file").write_text("not a sweep")
    with pytest.raises(UserError, match="no sweep"):
        E.run_sweep(MICRO, tmp_path / "x", InlineExecutor(), resume=True, allow_dirty=True, stream=None)


def test_a_dirty_tree_needs_allow_dirty(tmp_path, monkeypatch):
    from policies.experiment_store import check_clean

    dirty = {"commit": "abc", "dirty": True, "changed": ["policies/a.py", "policies/b.py", "gcs/c.py", "gcs/d.py"]}
    with pytest.raises(UserError, match=r"uncommitted changes \(policies/a.py, policies/b.py, gcs/c.py and 1 more\)"):
        check_clean(dirty, allow_dirty=False)
    check_clean(dirty, allow_dirty=True)
    check_clean({"commit": "abc", "dirty": False, "changed": []}, allow_dirty=False)
    # the driver refuses before it creates the output directory or starts a worker
    monkeypatch.setattr(E, "code_version", lambda: dirty)
    with pytest.raises(UserError, match="--allow-dirty"):
        E.run_sweep(MICRO, tmp_path / "s", lambda: pytest.fail("no executor for a refused sweep"), stream=None)
    assert not (tmp_path / "s").exists()


def test_profiles_scale():
    paper, study, quick = EP.PROFILES["paper"], EP.PROFILES["study"], EP.PROFILES["quick"]
    assert paper.runs == 10 and paper.trials == 1000 and paper.checkpoint_every == 10
    assert paper.eval_episodes >= 20 and paper.final_episodes >= 200 and len(paper.checkpoint_trials()) == 100
    assert set(study.arms) == set(EP.ARMS) and study.runs >= 10 and study.final_episodes >= 200
    assert study.eval_episodes >= 20 and study.attack_episodes >= 30
    assert quick.arms == study.arms and quick.test_configs == study.test_configs and quick.trials < study.trials
    assert "quick" in quick.describe() and "2 paired runs" in quick.describe()
    for p in EP.PROFILES.values():  # what a sweep records is what it reads back
        assert EP.profile_from_mapping(json.loads(json.dumps(to_mapping(p)))) == p
    with pytest.raises(UserError, match="profile key 'advice'"):
        EP.profile_from_mapping({**to_mapping(quick), "advice": [0.0]})
    with pytest.raises(UserError, match="--profile"):
        EP.get_profile("nope")
    assert EP.test_scenario("faster").enemies.speed_m_s == (8.0, 9.5)
    assert EP.test_scenario("blind").params.pr_eo == 0.6 and EP.test_scenario("crowded").enemies.count == (6, 9)
    assert EP.test_scenario("manoeuvre").enemies.weave_rad == 0.9 and EP.test_scenario(
        "manoeuvre"
    ).enemies.speed_m_s == (5.0, 8.0)
    seen = EP.test_scenario("seen")
    assert seen.enemies.speed_m_s == (5.0, 8.0) and seen.params.pr_gr == 0.8  # the calibrated contested


def test_arms_are_paired_and_distinct(tmp_path):
    """Run r of every arm has learner seed r (the same training worlds); the arms differ only by their knobs."""
    jobs = {j["key"]: j for j in EP.plan(EP.PROFILES["quick"], tmp_path) if j["kind"] == "train"}
    for r in range(2):
        cfgs = {a: jobs[f"train-{a}-r{r}"]["config"] for a in EP.ARMS}
        assert {c["seed"] for c in cfgs.values()} == {r} and {c["scenario"] for c in cfgs.values()} == {"contested"}
        assert cfgs["ai"]["advice"] == 0.0 and cfgs["advice-10"]["advice"] == 0.1
        assert cfgs["imitation"]["eps_end"] == 1.0 and cfgs["imitation"]["beta"] == 0.0
        assert cfgs["action-20"]["reward_advice"] == 0.0 and cfgs["reward-20"]["advice"] == 0.0
        assert cfgs["trained-20"]["expert"].endswith("pseudo-human/checkpoints/trial_000020.pt")
        assert jobs[f"train-trained-20-r{r}"]["deps"] == ["train-pseudo-human"]
        assert cfgs["paper-reward-20"]["reward"] == "paper"
    assert jobs["train-pseudo-human"]["config"]["seed"] not in range(10)


def test_full_imitation_flies_the_expert_only(tmp_path):
    """The imitation arm: every sample is the expert's (B_H), the AI's buffer stays empty."""
    from policies.train_config import config_from
    from policies.training import train

    arm = dict(EP.ARMS["imitation"].train)
    cfg = config_from({"scenario": "contested", "link": "inproc", "tactic": "closest", "trials": 2, "seed": 3,
                       "learning_starts": 50, "batch_size": 16, **arm}, "test")  # fmt: skip
    train(cfg, tmp_path / "run")
    rows = [json.loads(s) for s in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    assert rows[-1]["b_a"] == 0 and rows[-1]["b_h"] > 0 and rows[-1]["epsilon"] == 1.0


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
    tiny = dataclasses.replace(MICRO, name="tiny-ray", arms=("advice-20",), trials=2, checkpoint_every=2, attacks=())
    ex = make_executor(1, "local")
    assert ex.name == "ray" and ex.slots == 1
    ran: list[str] = []
    f = E.run_sweep(
        tiny, tmp_path / "ray", ex, allow_dirty=True, stream=None, on_result=lambda j, r: ran.append(j["key"])
    )
    assert f["complete"] and sorted(ran) == sorted(j["key"] for j in EP.plan(tiny, tmp_path / "ray"))
    assert f["time"]["executor"] == "ray" and f["curves"]["advice-20"]["trials"] == [2]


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
    proc = cuas("--profile", "smoke", "--out", str(tmp_path / "full"), "--allow-dirty")
    assert proc.returncode == 2 and "--resume" in proc.stderr and "Traceback" not in proc.stderr
    for flag in ("--report-only", "--resume"):  # both read the profile from the sweep, which is not there
        proc = cuas("--out", str(tmp_path / "full"), flag, "--allow-dirty")
        assert proc.returncode == 2 and f"{flag}: " in proc.stderr and "no sweep" in proc.stderr, proc.stderr
    proc = cuas("--help")
    assert proc.returncode == 0 and all(p in proc.stdout for p in ("study", "paper", "quick", "smoke"))


@pytest.mark.integration
def test_results_doc_is_written_from_the_json_alone(swept, tmp_path):
    """bench/results_doc.py: the document from a sweep's record and a pilot, and --check sees a typed-in edit."""
    import pathlib

    root = pathlib.Path(__file__).resolve().parents[2]
    pilot = tmp_path / "pilot.json"
    run = subprocess.run(
        [sys.executable, str(root / "bench" / "pilot.py"), str(pilot), "--episodes", "1", "--trials", "2",
         "--check-every", "1", "--final", "1", "--potential-trials", "1", "--workers", "1"],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert run.returncode == 0, run.stderr
    assert {lv["lever"] for lv in json.loads(pilot.read_text())["levers"]} >= {"enemies at 5-8 m/s"}
    rec, doc = tmp_path / "record", tmp_path / "RESULTS.md"
    tool = [sys.executable, str(root / "bench" / "results_doc.py"), "--record", str(rec), "--doc", str(doc)]
    assert subprocess.run([*tool, "--sweep", str(swept[0]), "--pilot", str(pilot)], timeout=120).returncode == 0
    text = doc.read_text()
    f = json.loads((rec / "results.json").read_text())
    assert f"`{f['code']['commits_that_ran_jobs'][0][:12]}`" in text and "## The claims" in text
    assert all(f"**{c['verdict']}**" in text for c in f["claims"].values())
    assert (rec / "plots" / "arms.png").exists() and (rec / "sessions.jsonl").exists()
    assert subprocess.run([*tool, "--check"], capture_output=True, timeout=120).returncode == 0
    doc.write_text(text.replace("Verdict:", "Verdict (typed):", 1))
    assert subprocess.run([*tool, "--check"], capture_output=True, timeout=120).returncode == 1


def test_the_committed_results_doc_is_what_its_record_gives():
    """docs/RESULTS.md is bench/results_doc.py's rendering of docs/results/study (no number typed)."""
    import pathlib

    root = pathlib.Path(__file__).resolve().parents[2]
    r = subprocess.run([sys.executable, str(root / "bench" / "results_doc.py"), "--check"], capture_output=True,
                       text=True, timeout=120)  # fmt: skip
    assert r.returncode == 0, r.stdout + r.stderr
