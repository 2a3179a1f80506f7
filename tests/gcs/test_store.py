"""The trial store: round trips, the demonstration export, the CLI, and survival of SIGKILL."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from gcs.cli import main as cuas
from gcs.store import TrialStore
from policies.demonstrations import load_demonstrations
from sim_vehicles.errors import UserError


def _record_trial(root: Path, ticks: int = 10, n: int = 3, demo: tuple[int, int] | None = (3, 6)) -> int:
    with TrialStore(root) as store:
        rec = store.begin_trial(
            scenario="decoy", seed=7, tactic="closest", policy="heuristic", tlog_path=root / "t.tlog"
        )
        for t in range(1, ticks + 1):
            if demo and t == demo[0]:
                rec.demo_start(t)
                rec.add_intervention(t, "demo start", "demo")
            in_demo = bool(demo) and demo[0] <= t <= demo[1]
            source = np.array(["operator" if (in_demo and i == 0) else "ai" for i in range(n)])
            obs = np.stack([np.array([t, i, 0.5]) for i in range(n)])
            rec.add_samples(
                t,
                np.arange(n),
                obs,
                np.full((n, 2), 0.1 * t),
                np.full(n, -1.0),
                obs + 1,
                t == ticks,
                source,
                reward_h=np.where(source == "operator", 1.0, 0.0),
            )
            if demo and t == demo[1]:
                rec.demo_stop(t)
            rec.end_tick(t)
        rec.finish("success", ticks, neutralized=3)
        return rec.trial_id


def test_round_trip(tmp_path):
    tid = _record_trial(tmp_path)
    with TrialStore.open(tmp_path) as store:
        assert store._con.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
        t = store.trial(tid)
        assert (t.scenario, t.seed, t.tactic, t.policy, t.outcome, t.ticks) == (
            "decoy",
            7,
            "closest",
            "heuristic",
            "success",
            10,
        )
        assert t.info == {"neutralized": 3} and t.ended_at and t.tlog_path.endswith("t.tlog")
        s = store.samples(tid)
        assert len(s) == 30 and s.obs.shape == (30, 3) and s.action.shape == (30, 2)
        assert s.done.sum() == 3 and set(s.source) == {"ai", "operator"}
        assert store.sample_counts(tid) == {"operator": 4, "expert": 0, "ai": 26}
        demo = store.samples(tid, demonstrations_only=True, sources=("operator",))
        assert demo.tick.tolist() == [3, 4, 5, 6] and (demo.drone == 0).all()
        assert store.demonstrations(tid) == [{"start_tick": 3, "stop_tick": 6}]
        assert store.interventions(tid)[0]["kind"] == "demo"
        with pytest.raises(UserError, match="no trial 99"):
            store.trial(99)


def test_export_and_load(tmp_path):
    tid = _record_trial(tmp_path)
    _record_trial(tmp_path, demo=None)  # no demonstration: contributes nothing
    out = tmp_path / "demo" / "human"  # no suffix: the file is written exactly there
    with TrialStore.open(tmp_path) as store:
        assert store.export_demonstrations(out) == 4
    d = load_demonstrations(out)
    assert len(d) == 4 and d.human.all() and (d.trial == tid).all()
    np.testing.assert_allclose(d.next_obs, d.obs + 1)
    np.testing.assert_allclose(d.action[:, 0], 0.1 * d.tick)
    assert (d.reward == -1).all() and (d.reward_h == 1).all() and d.done.dtype == bool
    with pytest.raises(UserError):
        load_demonstrations(tmp_path / "missing.npz")
    (tmp_path / "junk.npz").write_bytes(b"PK not a zip")
    with pytest.raises(UserError):
        load_demonstrations(tmp_path / "junk.npz")
    np.savez(tmp_path / "other.npz", obs=np.zeros(3))
    with pytest.raises(UserError, match="not a demonstration file"):
        load_demonstrations(tmp_path / "other.npz")


def test_source_codes_and_bad_sources(tmp_path):
    with TrialStore(tmp_path) as store:
        rec = store.begin_trial(scenario="default")
        rec.add_samples(
            1,
            np.arange(4),
            np.zeros((4, 2)),
            np.zeros((4, 3)),
            0.0,
            np.zeros((4, 2)),
            False,
            np.array([0, 1, 2, 3], dtype=np.int8),
        )  # policies.supervision.Source codes
        with pytest.raises(ValueError):
            rec.add_samples(1, [0], np.zeros((1, 2)), np.zeros((1, 3)), 0.0, np.zeros((1, 2)), False, "human")
        with pytest.raises(ValueError):
            rec.add_samples(1, [0], np.zeros((1, 2)), np.zeros((1, 3)), 0.0, np.zeros((1, 2)), False, np.array([7]))
        rec.end_tick(1)
        assert store.samples(rec.trial_id).source.tolist() == ["ai", "ai", "expert", "operator"]


def test_missing_store_is_a_user_error(tmp_path):
    with pytest.raises(UserError, match="no trial store"):
        TrialStore.open(tmp_path / "nowhere")
    assert not (tmp_path / "nowhere").exists()


def test_cli(tmp_path, capsys):
    tid = _record_trial(tmp_path)
    assert cuas(["trials", "list", "--record", str(tmp_path), "--json"]) == 0
    listed = json.loads(capsys.readouterr().out)
    assert [t["id"] for t in listed["trials"]] == [tid] and listed["trials"][0]["samples"] == 30
    assert cuas(["trials", "show", str(tid), "--record", str(tmp_path), "--json"]) == 0
    shown = json.loads(capsys.readouterr().out)
    assert shown["trial"]["outcome"] == "success" and shown["samples"]["operator"] == 4
    assert cuas(["trials", "show", str(tid), "--record", str(tmp_path)]) == 0
    assert "interventions 1" in capsys.readouterr().out
    out = tmp_path / "d.npz"
    assert cuas(["trials", "export", "--demonstrations", str(out), "--record", str(tmp_path), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["samples"] == 4 and len(load_demonstrations(out)) == 4
    assert cuas(["trials", "list", "--record", str(tmp_path)]) == 0
    assert "decoy" in capsys.readouterr().out
    # one-line errors, exit 2
    assert cuas(["trials", "show", "42", "--record", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "no trial 42" in err and len(err.strip().splitlines()) == 1
    assert cuas(["trials", "list", "--record", str(tmp_path / "none")]) == 2
    err = capsys.readouterr().err
    assert "no trial store" in err and len(err.strip().splitlines()) == 1


CHILD = textwrap.dedent(
    """
    import sys, time
    import numpy as np
    from gcs.store import TrialStore
    store = TrialStore(sys.argv[1])
    rec = store.begin_trial(scenario="default", seed=1, tactic="closest", policy="heuristic")
    n = 4
    for t in range(1, 10_000):
        rec.add_samples(t, np.arange(n), np.full((n, 3), t), np.zeros((n, 2)), 0.0, np.full((n, 3), t + 1), False, "ai")
        rec.add_intervention(t, f"vel 1 0.5 {t}", "vel", 1)
        if t == 5:
            rec.demo_start(t)
        if t == 25:
            # half of this tick is buffered, then the process dies before end_tick
            print("pending", t, flush=True)
            time.sleep(60)
        rec.end_tick(t)
        print("committed", t, flush=True)
    """
)


@pytest.mark.integration
def test_sigkill_loses_at_most_the_current_tick(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[2]))
    proc = subprocess.Popen([sys.executable, "-c", CHILD, str(tmp_path)], stdout=subprocess.PIPE, text=True, env=env)
    last = 0
    try:
        deadline = time.monotonic() + 60
        for line in proc.stdout:
            word, t = line.split()
            if word == "committed":
                last = int(t)
            else:
                break
            assert time.monotonic() < deadline
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    assert proc.returncode == -signal.SIGKILL and last == 24
    with TrialStore.open(tmp_path) as store:
        (t,) = store.trials()
        assert t.ticks == 24 and t.outcome is None
        s = store.samples(t.id)
        assert len(s) == 4 * 24 and s.tick.max() == 24  # every committed tick whole, the pending one absent
        assert np.bincount(s.tick)[1:].tolist() == [4] * 24
        assert len(store.interventions(t.id)) == 24
        assert store.demonstrations(t.id) == [{"start_tick": 5, "stop_tick": None}]
        assert len(store.samples(t.id, demonstrations_only=True, sources=("ai",))) == 4 * 20


# -- created when the first trial begins -------------------------------------------------------


def test_the_store_is_created_when_the_first_trial_begins(tmp_path):
    root = tmp_path / "a" / "b"
    with TrialStore(root) as store:
        assert not (tmp_path / "a").exists()  # a station that fails before its first trial leaves nothing
        assert store.trials() == [] and store.sample_counts(1) == {"operator": 0, "expert": 0, "ai": 0}
        assert store.interventions(1) == [] and store.demonstrations(1) == []
        with pytest.raises(UserError, match="no trial 1"):
            store.trial(1)
        assert not (tmp_path / "a").exists()  # reading does not create it either
        rec = store.begin_trial(scenario="default", seed=3)
        assert store.path.is_file() and store.path == root / "trials.sqlite"
        rec.add_samples(1, [0], np.zeros((1, 2)), np.zeros((1, 3)), 0.0, np.zeros((1, 2)), False, "ai")
        rec.end_tick(1)
        rec.finish("success", 1)
        assert [t.seed for t in store.trials()] == [3] and store.sample_counts(rec.trial_id)["ai"] == 1
    with TrialStore.open(root) as store:
        assert store._con.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
        assert store.trial(1).outcome == "success"


def test_a_store_created_meanwhile_by_another_process_is_read_and_appended_to(tmp_path):
    with TrialStore(tmp_path / "runs") as waiting:
        assert waiting.trials() == []
        first = _record_trial(tmp_path / "runs")  # another writer creates it
        assert [t.id for t in waiting.trials()] == [first]
        second = waiting.begin_trial(scenario="decoy")
        second.finish("defeat", 0)
        assert [t.id for t in waiting.trials()] == [first, second.trial_id]


def test_a_bad_record_directory_is_refused_before_anything_starts(tmp_path):
    (tmp_path / "file").write_text("x")
    for root in (tmp_path / "file", tmp_path / "file" / "runs"):
        with pytest.raises(UserError, match="cannot create the trial store directory"):
            TrialStore(root)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "trials.sqlite").write_bytes(b"not a database, longer than one sqlite header" * 4)
    with pytest.raises(UserError, match="not a trial store"):
        TrialStore(tmp_path / "junk")  # an existing file is checked at once, as before


@pytest.mark.integration
@pytest.mark.parametrize("demo, line", [(None, "demos       0"), ((3, 6), "demos       1: 3-6")])
def test_trials_show_lists_the_demonstrations(tmp_path, demo, line):
    tid = _record_trial(tmp_path, demo=demo)
    r = subprocess.run(
        [sys.executable, "-m", "gcs", "trials", "show", str(tid), "--record", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 0, r.stderr
    assert [ln for ln in r.stdout.splitlines() if ln.startswith("demos")] == [line]
