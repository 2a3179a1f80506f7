"""Live HITL training of the tactics layer in the station (``cuas gcs|run --learn DIR --layer tactics``):
the operator's ``assign`` orders are the layer's advice (B_H) for the drones they name, a drone the
operator flies itself gives no sample, and the run directory is ``cuas train --layer tactics``'s."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from gcs.app.learning import LiveTactics, learn_tactics_config
from gcs.app.station import Crew
from policies.tactics_net import load_tactics
from sim_vehicles.inproc import InprocLink
from sim_vehicles.scenario import load_scenario
from tests.gcs._live import scripted_station

# drone 1 after track 1 from the first tick on; drone 2 flown by the operator (no sample of the layer)
SCRIPT = "@2 assign 1 bearing 0 180\n   takeover 2\n   vel 2 0 0\n"


def live(tmp_path, script: str, *, max_ticks: int = 60, knobs: dict | None = None):
    sc = load_scenario("default")
    link = InprocLink(sc)
    cfg = learn_tactics_config(None, knobs or {}, scenario="default", drone_policy="heuristic")
    tactics = LiveTactics(cfg, tmp_path / "tac", scenario=sc)
    crew = Crew(link, sc, tactic="learned (training)", learned_tactic=tactics.tactic)
    station = scripted_station(link, crew, script, record=None, max_ticks=max_ticks, tactics=tactics)
    samples: list[tuple[np.ndarray, np.ndarray]] = []
    choose = tactics.hooks.choose

    def spy(feats, ok, greedy, ally_pos_m, tracks):
        rows = choose(feats, ok, greedy, ally_pos_m, tracks)
        _, sampled, advised = tactics.hooks.pending
        orders = station.stack.supervisor.orders
        samples.append((rows.copy(), sampled.copy(), advised.copy(), orders.target_id.copy(), tracks.ids.copy()))
        return rows

    tactics.tactic.choose = spy
    try:
        res = station.run_trial(3)
    finally:
        station.close()
        link.close()
    return tactics, res, samples


def test_the_operators_assign_is_the_advice_and_a_flown_drone_gives_no_sample(tmp_path):
    tactics, _, samples = live(tmp_path, SCRIPT, knobs={"advice": 0.0, "eps_start": 0.0, "eps_end": 0.0})
    ordered_decisions = 0
    for rows, sampled, advised, target_id, ids in samples:
        if target_id[0] >= 0 and target_id[0] in ids:  # drone 1's order stands: its row is that track's, advised
            ordered_decisions += 1
            assert ids[rows[0]] == target_id[0] and advised[0] and sampled[0] == rows[0]
        assert not advised[2:].any()  # no advice for the drones nobody ordered (epsilon 0, phi_H 0)
        if len(ids) and tactics.hooks.stack.supervisor.orders.motion_on[1]:
            assert sampled[1] == -1  # flown by the operator: not the layer's choice
    assert ordered_decisions >= 3
    learner = tactics.run.learner
    assert len(learner.b_h) >= ordered_decisions - 1  # every closed advised sample went to B_H...
    assert len(learner.b_a) > 0  # ...the others to B_A
    rows = [json.loads(x) for x in (tmp_path / "tac" / "metrics.jsonl").read_text().splitlines()]
    assert len(rows) == 1 and rows[0]["seed"] == 3 and rows[0]["advised_decisions"] >= ordered_decisions
    assert load_tactics(tmp_path / "tac" / "tactics.pt") is not None  # written when the station stops
    assert (tmp_path / "tac" / "checkpoints" / "trial_000000.pt").is_file()  # the untrained scorer


def test_without_orders_nothing_is_advised(tmp_path):
    tactics, _, samples = live(tmp_path, "# no orders\n", knobs={"advice": 0.0})
    assert samples and not any(a.any() for _, _, a, _, _ in samples)
    assert len(tactics.run.learner.b_h) == 0


def cuas(*args, timeout=300):
    return subprocess.run(
        [sys.executable, "-m", "gcs", *args], capture_output=True, text=True, timeout=timeout, check=False
    )


@pytest.mark.parametrize(
    "extra, needle",
    [
        (["--layer", "tactics"], "--layer: only with --learn DIR"),
        (["--learn", "{d}", "--layer", "tactics", "--tactic", "threat"], "flies the tactics layer it trains"),
        (["--learn", "{d}", "--layer", "tactics", "--r-h-scale", "-1"], "r_h_scale: -1.0 is outside"),
        (["--learn", "{d}", "--layer", "tactics", "--learn-config", "{cfg}"], "the pseudo-human that advises"),
        (["--learn", "{d}", "--layer", "tactics", "--learn-config", "{bad}"], "drone_policy: the station decides"),
    ],
)
def test_bad_flags_of_a_live_tactics_training_are_one_line_errors(tmp_path, extra, needle):
    (tmp_path / "c.yaml").write_text("expert: watch-operator\n")
    (tmp_path / "b.yaml").write_text("drone_policy: pretrained\n")
    fill = {"d": str(tmp_path / "tac"), "cfg": str(tmp_path / "c.yaml"), "bad": str(tmp_path / "b.yaml")}
    r = cuas("run", "--scenario", "decoy", "--no-record", *[a.format(**fill) for a in extra], timeout=60)
    assert r.returncode == 2 and needle in r.stderr, r.stderr
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "tac").exists()


@pytest.mark.slow
def test_a_scripted_operator_teaches_the_layer_over_mavlink_and_it_resumes(tmp_path):
    """Over MAVLink/UDP (cuas run: a swarm subprocess): two trials advised by the decoy operator's
    script, then one more with --resume; the seeds go on, and a drone-layer --resume is refused."""
    d = tmp_path / "tac"
    script = "policies/scripts/decoy-operator.cuas"
    r = cuas("run", "--scenario", "decoy", "--learn", str(d), "--layer", "tactics", "--script", script,
             "--episodes", "2", "--no-record", "--quiet")  # fmt: skip
    assert r.returncode == 0, r.stderr
    r = cuas("run", "--scenario", "decoy", "--learn", str(d), "--layer", "tactics", "--resume", "--script", script,
             "--episodes", "1", "--no-record", "--quiet")  # fmt: skip
    assert r.returncode == 0, r.stderr
    rows = [json.loads(x) for x in (d / "metrics.jsonl").read_text().splitlines()]
    assert [x["trial"] for x in rows] == [1, 2, 3] and [x["seed"] for x in rows] == [0, 1, 2]
    assert all(x["advised_decisions"] > 0 for x in rows) and rows[-1]["b_h"] > rows[0]["b_h"] > 0
    r = cuas("eval", "--tactic", "learned", "--tactic-policy", str(d / "tactics.pt"), "--scenario", "decoy",
             "--episodes", "1", "--no-progress")  # fmt: skip
    assert r.returncode == 0 and "on decoy: success" in r.stdout, r.stderr
    r = cuas("run", "--scenario", "decoy", "--learn", str(d), "--resume", "--no-record", timeout=60)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr


def test_the_operators_reward_reaches_the_sample_of_the_drone_it_names(tmp_path):
    """``reward 1 +1`` at tick 20: drone 1's sample of the decision in play carries r_H = +0.25
    beside the team's reward, the others' samples of that decision do not."""
    script = "@2 assign 1 bearing 0 180\n@20 reward 1 +1\n@40 reward 3 -1\n"
    tactics, _, _ = live(tmp_path, script, knobs={"advice": 0.0, "eps_start": 0.0, "eps_end": 0.0, "r_h_scale": 0.25})
    assert tactics.hooks.rewarded == 2
    learner = tactics.run.learner
    r_h = learner.b_h.r[: len(learner.b_h)].astype(float)  # drone 1's samples (its assign stands all trial)
    r_a = learner.b_a.r[: len(learner.b_a)].astype(float)

    def near(x, values):
        return bool(np.isclose(values, x, atol=1e-5).any())

    # a decision's samples share the team's reward: drone 1's is 0.25 above one of them once, drone 3's 0.25 below
    lifted = [x for x in r_h if not near(x, r_a)]
    assert len(lifted) == 1 and near(lifted[0] - 0.25, r_a)
    lowered = [x for x in r_a if near(x + 0.25, r_a) and not near(x, r_h)]
    assert lowered  # drone 3's sample of the decision at tick 40: -0.25


def test_the_pseudo_humans_grade_is_plus_where_the_drone_took_threats_track(tmp_path):
    from policies.tactics_learning import TacticsConfig, TacticsRun

    run = TacticsRun(TacticsConfig(scenario="default", reward_advice=1.0, r_h_scale=0.5), None)
    h = run.hooks
    link = InprocLink(run.scenario)
    try:
        tick = link.reset(5)
    finally:
        link.close()
    h.begin(tick)
    from tests.policies.test_tactics_net import _tracks

    area = np.asarray(run.scenario.params.p_ra_m, dtype=float)
    tracks = _tracks([area + [1500.0, 0.0], area + [-600.0, 0.0]], [[-5.0, 0.0], [0.0, 0.0]])
    allies = np.array([area + [1400.0, 0.0], area + [-500.0, 0.0]])
    ok = np.ones(2, dtype=bool)
    expert = h.expert_tactic.assign(allies, ok, tracks)
    h.expert_tactic.reset()
    feats = np.zeros((2, 2, run.learner.b_a.x.shape[-1]), dtype=np.float32)
    wrong = 1 - expert
    h.choose(feats, ok, np.array([expert[0], wrong[1]]), allies, tracks)
    assert h.reward_h.tolist() == [0.5, -0.5] and h.rewarded == 2
