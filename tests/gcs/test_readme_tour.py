"""The README's tour of the ``cuas`` command, run as printed.

Every command line of the ``sh`` block under "A tour of the `cuas` command" runs here, through the
installed ``cuas`` entry point, in one scratch directory (so the README's relative paths,
``out/...``, ``runs/...``, ``demos.npz``, land there and the commands hand each other their
files exactly as the tour does). The block is parsed from README.md: a command added to it, or
changed, fails ``test_every_tour_command_is_covered`` until a test here (or in
``test_console_pty.py``) runs it.

What is substituted, and only where needed:

- ``cuas train --trials 300`` runs 3 trials (``--trials 3``; 300 take ~4.5 min), its resume
  ``--trials 400`` extends it to 4; ``cuas run --learn ... --episodes 30`` plays 1 trial; and the
  demonstrations training gets ``--trials 2`` (it has no ``--trials``, so it would run the
  default 300); ``--pretrain-updates 2000`` stays;
- ``cuas eval ... --episodes 20`` plays 1 episode (an ``overloaded`` episode is ~17 s);
- ``cuas train --layer tactics ... --trials 100`` runs 2 trials, and its ``cuas eval --tactic learned``
  1 episode; the live ``cuas run --learn ... --layer tactics ... --episodes 20`` plays 1 trial;
- ``cuas bench NAME --json`` gets ``--quick`` (its own smoke flag);
- ``cuas experiment --profile quick`` cannot be shortened by its own flags (the profile *is* the
  scale: about an hour of worker time): it runs as printed under ``-m slow`` only; the default
  run has the same command with ``--profile smoke`` as a stand-in for its outputs' shape;
- the real-time pair (``cuas swarm ... --speedup 10 ... --gcs 127.0.0.1:14550 --tlog ...`` and
  ``cuas gcs ... --console --viz --record runs/``) needs a terminal and two processes: it is run
  in ``tests/gcs/test_console_pty.py`` (``test_readme_realtime_pair``), with a free port in
  place of 14550.

Besides the README's pipeline, one setup step is not a README line: a short ``cuas run`` whose
operator script records a demonstration (``demo start``/``demo stop``) of one drone over known
ticks, so that what ``cuas trials export`` writes of it can be checked exactly (the
decoy-operator trial records its takeovers as a demonstration too; both are exported).
"""

from __future__ import annotations

import json
import os
import shlex
import shutil
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
README = ROOT / "README.md"
TOUR_HEADING = "## A tour of the `cuas` command"


def cuas_executable() -> str:
    """The installed ``cuas`` entry point (``.venv/bin/cuas`` next to the interpreter)."""
    here = Path(sys.executable).with_name("cuas")
    if here.is_file():
        return str(here)
    found = shutil.which("cuas")
    if found is None:
        pytest.skip("no cuas entry point installed")
    return found


def tour_commands(readme: Path = README) -> list[str]:
    """The command lines of the tour's ``sh`` block, in order (``a ; b`` is two commands)."""
    text = readme.read_text()
    head = text.index(TOUR_HEADING)
    start = text.index("```sh\n", head) + len("```sh\n")
    end = text.index("```", start)
    out = []
    for line in text[start:end].splitlines():
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        out += [part.strip() for part in line.split(";") if part.strip()]
    return out


def tour_command(prefix: str) -> str:
    """The one tour command that starts with ``prefix`` (a test names its command this way)."""
    found = [c for c in tour_commands() if c.startswith(prefix)]
    assert len(found) == 1, f"{prefix!r} matches {found} in the README's tour"
    return found[0]


def adapt(command: str, *, values: dict[str, str] | None = None, extra: tuple[str, ...] = ()) -> list[str]:
    """``command`` as an argv for the installed ``cuas``: each flag of ``values`` (which must be
    in the command) gets that value instead of the printed one, ``extra`` flags are appended."""
    argv = shlex.split(command)
    assert argv[0] == "cuas", command
    for flag, value in (values or {}).items():
        assert flag in argv, f"{flag} is not in the README's {command!r}"
        argv[argv.index(flag) + 1] = value
    return [cuas_executable(), *argv[1:], *extra]


# the tour commands run elsewhere (they need a terminal and two processes)
ELSEWHERE = {
    "cuas swarm --scenario decoy --seed 0 --speedup 10 --gcs 127.0.0.1:14550 --tlog out/blue.tlog": "test_console_pty.test_readme_realtime_pair",
    "cuas gcs --tactic closest --policy pretrained --console --viz --record runs/": "test_console_pty.test_readme_realtime_pair",
}
COVERED: set[str] = set()  # filled by ``covers`` as this module is imported


def covers(*commands: str):
    """Mark a test as running these README commands (checked against the README)."""
    COVERED.update(commands)
    return lambda f: f


@pytest.fixture(scope="module")
def tour(tmp_path_factory) -> Path:
    """The scratch directory every tour command runs in (its relative paths land here)."""
    return tmp_path_factory.mktemp("tour")


def run(argv: list[str], cwd: Path, timeout: float = 120.0) -> subprocess.CompletedProcess:
    env = dict(os.environ, MPLBACKEND="Agg")
    t0 = time.monotonic()
    r = subprocess.run(
        argv, cwd=cwd, capture_output=True, text=True, timeout=timeout, env=env, stdin=subprocess.DEVNULL
    )
    r.wall_s = time.monotonic() - t0  # type: ignore[attr-defined]
    assert "Traceback" not in r.stderr, f"{shlex.join(argv)}:\n{r.stderr[-3000:]}"
    assert r.returncode == 0, f"{shlex.join(argv)} exited {r.returncode}:\n{r.stdout[-2000:]}\n{r.stderr[-3000:]}"
    return r


def one_json(r: subprocess.CompletedProcess) -> dict:
    lines = [ln for ln in r.stdout.splitlines() if ln.strip()]
    assert len(lines) == 1, r.stdout[-2000:]  # --json: one object on stdout, nothing else
    return json.loads(lines[0])


# -- the README itself --------------------------------------------------------------------------


def test_every_tour_command_is_covered():
    cmds = tour_commands()
    assert len(cmds) == len(set(cmds)) >= 10, cmds  # the block was found, no command twice
    assert set(cmds) == COVERED | set(ELSEWHERE), (
        f"in the README but run by no test: {sorted(set(cmds) - COVERED - set(ELSEWHERE))}; "
        f"run by a test but no longer in the README: {sorted((COVERED | set(ELSEWHERE)) - set(cmds))}"
    )
    assert not COVERED & set(ELSEWHERE)
    from tests.gcs import test_console_pty

    for where in set(ELSEWHERE.values()):
        assert hasattr(test_console_pty, where.split(".")[1]), where


def test_tour_parser_sees_commands_joined_by_a_semicolon(tmp_path):
    fake = tmp_path / "README.md"
    fake.write_text(
        f"intro\n```sh\ncuas nope\n```\n{TOUR_HEADING}\n\ntext\n\n```sh\n# a comment\n"
        "cuas a --x 1\n\ncuas b ; cuas c --y\n```\n```sh\ncuas later\n```\n"
    )
    assert tour_commands(fake) == ["cuas a --x 1", "cuas b", "cuas c --y"]


# -- the world alone, detection logs, the tracker --------------------------------------------------

SIM_PLOT = "cuas sim --scenario default --seed 0 --plot out/default.png"
SIM_DETLOG = "cuas sim --scenario default --seed 1 --detections-log out/d.jsonl"
TRACK = "cuas track --detections out/d.jsonl --out out/t.jsonl --truth out/d.truth.jsonl"


@covers(SIM_PLOT)
def test_sim_with_plot(tour):
    r = run(adapt(tour_command(SIM_PLOT)), tour)
    png = tour / "out" / "default.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    assert "default seed 0" in r.stdout and "out/default.png" in r.stdout


@pytest.fixture(scope="module")
def detections_log(tour) -> subprocess.CompletedProcess:
    return run(adapt(tour_command(SIM_DETLOG)), tour)


@covers(SIM_DETLOG)
def test_sim_writes_a_detection_log_with_its_siblings(tour, detections_log):
    for name in ("d.jsonl", "d.allies.jsonl", "d.truth.jsonl"):
        lines = (tour / "out" / name).read_text().splitlines()
        assert len(lines) > 50, name
        json.loads(lines[0])


@covers(TRACK)
def test_track_replays_the_log_against_truth(tour, detections_log):
    r = run(adapt(tour_command(TRACK)), tour)
    figures = dict(kv.split("=", 1) for kv in (r.stdout + r.stderr).split() if "=" in kv)
    assert int(figures["bad_lines"]) == 0 and int(figures["ticks"]) > 50
    assert float(figures["gospa_mean"]) >= 0 and 0 < float(figures["rmse_ratio"]) < 1.5
    assert len((tour / "out" / "t.jsonl").read_text().splitlines()) > 50


# -- the two processes in lockstep, the trial store ---------------------------------------------------

RUN = "cuas run --scenario decoy --seed 0 --tactic closest --script decoy-operator"
LIST = "cuas trials list --record runs/"
EXPORT = "cuas trials export --record runs/ --demonstrations demos.npz"
# not a README line: a short trial whose operator records a demonstration (see the docstring)
DEMO_SCRIPT = """\
@3  demo start
    takeover 3
@10 vel 3 1.0 90
@40 demo stop
@41 release 3
"""


@pytest.fixture(scope="module")
def store(tour) -> dict:
    """The README's ``cuas run`` (its default ``--record runs/``), then the demonstration trial."""
    r = run(adapt(tour_command(RUN)), tour)
    (tour / "demo.cuas").write_text(DEMO_SCRIPT)
    demo = run(
        [
            cuas_executable(),
            "run",
            "--scenario",
            "decoy",
            "--seed",
            "1",
            "--script",
            "demo.cuas",
            "--max-ticks",
            "60",
            "--quiet",
            "--json",
        ],
        tour,
    )
    return {"run": r, "demo": one_json(demo)}


@covers(RUN)
def test_run_decoy_with_the_operator_script(tour, store):
    out = store["run"].stdout
    assert "success after" in out and "3 enemies neutralized" in out, out
    assert (tour / "runs" / "trials.sqlite").is_file()
    assert list((tour / "runs" / "tlogs").glob("*.tlog")) and list((tour / "runs" / "plots").glob("*.png"))


@covers(LIST)
def test_trials_list(tour, store):
    r = run(adapt(tour_command(LIST)), tour)
    rows = [ln.split() for ln in r.stdout.splitlines()[1:] if ln.strip()]
    assert [row[0] for row in rows] == ["1", "2"], r.stdout
    assert rows[0][1] == "decoy" and rows[0][5] == "success"
    assert rows[1][1] == "decoy" and rows[1][5] == "stopped"


@pytest.fixture(scope="module")
def demos(tour, store) -> subprocess.CompletedProcess:
    return run(adapt(tour_command(EXPORT)), tour)


@covers(EXPORT)
def test_trials_export_writes_the_demonstration(tour, demos):
    n = int(demos.stdout.split()[1])  # "wrote N demonstration samples from 2 trials to demos.npz"
    assert "from 2 trials" in demos.stdout, demos.stdout
    with np.load(tour / "demos.npz") as z:
        lengths = {k: z[k].shape[0] for k in z.files if z[k].ndim >= 1}
        trial, tick, drone, source = z["trial"], z["tick"], z["drone"], z["source"]
    assert lengths and set(lengths.values()) == {n}, lengths
    assert set(source.tolist()) == {"operator"}
    # the decoy-operator trial: drones 3, 4 and 5 (indices 2-4), taken over at tick 5
    op = trial == 1
    assert op.any() and set(drone[op].tolist()) == {2, 3, 4} and tick[op].min() >= 5
    # the demonstration trial: drone 3, flown by the operator from tick 3, inside the demonstration of ticks 3..40
    demo = trial == 2
    assert 30 <= demo.sum() <= 40 and set(drone[demo].tolist()) == {2}, demos.stdout
    assert op.sum() + demo.sum() == n


# -- training, resuming, evaluating ----------------------------------------------------------------

TRAIN = "cuas train --scenario default --advice 0.2 --expert heuristic --trials 300 --seed 0 --out runs/t0"
RESUME = "cuas train --resume runs/t0 --trials 400"
EVAL = "cuas eval --tactic threat --policy runs/t0/policy.pt --scenario overloaded --episodes 20 --json"
PRETRAIN = "cuas train --demonstrations demos.npz --pretrain-updates 2000 --out runs/t1"


def metrics_rows(run_dir: Path) -> list[str]:
    return (run_dir / "metrics.csv").read_text().splitlines()[1:]


@pytest.fixture(scope="module")
def t0(tour) -> subprocess.CompletedProcess:
    # 3 trials instead of 300 (~4.5 min): the same run directory, checkpoint and policy
    return run(adapt(tour_command(TRAIN), values={"--trials": "3"}), tour, timeout=180)


@covers(TRAIN)
def test_train(tour, t0):
    d = tour / "runs" / "t0"
    assert "trained 3 trials" in t0.stdout, t0.stdout
    assert len(metrics_rows(d)) == 3
    for name in ("config.yaml", "last.pt", "policy.pt", "metrics.jsonl"):
        assert (d / name).is_file(), name
    cfg = (d / "config.yaml").read_text()
    assert "advice: 0.2" in cfg and "expert: heuristic" in cfg and "trials: 3" in cfg


@covers(RESUME)
def test_train_resume(tour, t0):
    # the finished 3-trial run extended to 4 trials instead of 400: one more, nothing twice
    before = metrics_rows(tour / "runs" / "t0")
    r = run(adapt(tour_command(RESUME), values={"--trials": "4"}), tour, timeout=180)
    assert "trained 4 trials, 1 in this session" in r.stdout, r.stdout
    after = metrics_rows(tour / "runs" / "t0")
    assert after[:3] == before and len(after) == 4


@covers(EVAL)
def test_eval_the_trained_policy(tour, t0):
    # 1 episode instead of 20 (an overloaded episode is ~17 s)
    r = run(adapt(tour_command(EVAL), values={"--episodes": "1"}), tour)
    res = one_json(r)
    assert res["episodes"] == 1 and 0.0 <= res["success_rate"] <= 1.0 and res["mean_steps"] > 0


TRAIN_TACTICS = "cuas train --layer tactics --expert watch-operator --advice 0.2 --trials 100 --out runs/tac"
EVAL_TACTICS = "cuas eval --tactic learned --tactic-policy runs/tac/tactics.pt --scenario decoy-family --episodes 20"


@pytest.fixture(scope="module")
def tac(tour) -> subprocess.CompletedProcess:
    # 2 trials instead of 300: the same run directory and tactics checkpoint
    return run(
        adapt(tour_command(TRAIN_TACTICS), values={"--trials": "2"}, extra=("--no-progress",)), tour, timeout=300
    )


@covers(TRAIN_TACTICS)
def test_train_the_tactics_layer(tour, tac):
    d = tour / "runs" / "tac"
    assert "trained the tactics layer 2 trials" in tac.stdout, tac.stdout
    for name in ("config.yaml", "last.pt", "tactics.pt", "metrics.jsonl"):
        assert (d / name).is_file(), name
    cfg = (d / "config.yaml").read_text()
    assert "expert: watch-operator" in cfg and "scenario: decoy-family" in cfg


@covers(EVAL_TACTICS)
def test_eval_the_learned_tactics(tour, tac):
    # 1 episode instead of 20
    r = run(adapt(tour_command(EVAL_TACTICS), values={"--episodes": "1"}, extra=("--no-progress",)), tour)
    assert "runs/tac/tactics.pt + heuristic on decoy-family: success" in r.stdout, r.stdout


@covers(PRETRAIN)
def test_train_from_the_demonstrations(tour, demos):
    # 2 trials instead of the default 300; the 2000 pre-training updates as printed
    r = run(adapt(tour_command(PRETRAIN), extra=("--trials", "2")), tour, timeout=180)
    assert "trained 2 trials" in r.stdout, r.stdout
    updates = int(r.stdout.split(" updates")[0].rsplit(" ", 1)[1])
    assert updates >= 2000, r.stdout  # the pre-training on the exported demonstration counts
    cfg = (tour / "runs" / "t1" / "config.yaml").read_text()
    assert "demonstrations: demos.npz" in cfg and "pretrain_updates: 2000" in cfg
    assert (tour / "runs" / "t1" / "policy.pt").is_file()


# -- the experiments and the benchmarks ----------------------------------------------------------

EXPERIMENT = "cuas experiment --profile quick --out runs/exp-quick"
BENCH = "cuas bench world|link|track|train|gcs --json"
BENCH_KEYS = {
    "world": "world_ticks_per_s_5v3",
    "link": "link_ticks_per_s_5v3",
    "track": "track_ms_per_tick_100",
    "train": "train_ticks_per_s_inproc",
    "gcs": "gcs_loop_ms_p99_50v100",
}


def check_experiment(out: Path, r: subprocess.CompletedProcess, profile: str) -> None:
    assert f"results in runs/{out.name}/results.json" in r.stdout, r.stdout
    results = json.loads((out / "results.json").read_text())
    assert results["complete"] and not results["failed"], results.get("failed")
    assert (out / "summary.md").read_text().strip() and profile in json.dumps(results)


@covers(EXPERIMENT)
@pytest.mark.slow
def test_experiment_quick_as_printed(tour):
    # about ten minutes on 2 cores: only with -m slow (a developer's tree may be dirty: --allow-dirty)
    r = run(adapt(tour_command(EXPERIMENT), extra=("--allow-dirty",)), tour, timeout=3600)
    check_experiment(tour / "runs" / "exp-quick", r, "quick")


def test_experiment_command_with_the_smoke_profile(tour):
    # the README's experiment command with its scale flag at the smoke profile (a stand-in)
    r = run(
        adapt(
            tour_command(EXPERIMENT),
            values={"--profile": "smoke", "--out": "runs/exp-smoke"},
            extra=("--quiet", "--allow-dirty"),
        ),
        tour,
        timeout=300,
    )
    check_experiment(tour / "runs" / "exp-smoke", r, "smoke")


@covers(BENCH)
@pytest.mark.parametrize("name", sorted(BENCH_KEYS))
def test_bench(tour, name):
    argv = shlex.split(tour_command("cuas bench "))
    names = argv[2].split("|")
    assert sorted(names) == sorted(BENCH_KEYS), names  # one test per benchmark the README names
    argv[2] = name
    r = run(adapt(shlex.join(argv), extra=("--quick",)), tour, timeout=180)
    res = one_json(r)
    v = res[BENCH_KEYS[name]]
    assert isinstance(v, (int, float)) and np.isfinite(v) and v > 0, res
    assert res["calib_numpy_small_op_us"] > 0 and res["calib_python_loop_ns"] > 0


# -- live training: the operator teaches the AI (last: it records into the tour's trial store) ------------

LEARN = "cuas run --learn runs/live --script teach-intercept --episodes 30"


LEARN_TACTICS = "cuas run --scenario decoy --learn runs/tac-live --layer tactics --script decoy-operator --episodes 20"


@covers(LEARN_TACTICS)
def test_live_training_of_the_tactics_layer_with_the_decoy_script(tour):
    # 1 trial instead of 20
    r = run(adapt(tour_command(LEARN_TACTICS), values={"--episodes": "1"}), tour, timeout=180)
    assert "operator intervention" in r.stdout, r.stdout
    d = tour / "runs" / "tac-live"
    rows = [json.loads(x) for x in (d / "metrics.jsonl").read_text().splitlines()]
    assert len(rows) == 1 and rows[0]["advised_decisions"] > 0 and rows[0]["b_h"] > 0
    assert (d / "tactics.pt").is_file() and (d / "checkpoints" / "trial_000000.pt").is_file()


@covers(LEARN)
def test_live_training_with_the_teaching_script(tour):
    # 1 trial instead of 30 (a trial is ~10 s with the learner beside the loop)
    r = run(adapt(tour_command(LEARN), values={"--episodes": "1"}), tour, timeout=180)
    assert "operator intervention" in r.stdout, r.stdout
    d = tour / "runs" / "live"
    assert sorted(p.name for p in (d / "checkpoints").iterdir()) == ["trial_000000.pt", "trial_000001.pt"]
    assert len(metrics_rows(d)) == 1 and (d / "last.pt").is_file()
    assert "the drone layer is now" in r.stderr and "trial_000001.pt" in r.stderr
    con = sqlite3.connect(tour / "runs" / "trials.sqlite")
    try:
        (tid,) = con.execute("SELECT MAX(id) FROM trials").fetchone()
        sources = dict(con.execute("SELECT source, COUNT(*) FROM samples WHERE trial_id = ? GROUP BY source", (tid,)))
        rewarded = con.execute("SELECT COUNT(*) FROM samples WHERE trial_id = ? AND reward_h != 0", (tid,)).fetchone()
    finally:
        con.close()
    assert sources.get("operator", 0) > 0 and sources.get("ai", 0) > 0, sources  # action advice, tagged
    assert rewarded[0] > 0  # reward advice (reward all approach)
