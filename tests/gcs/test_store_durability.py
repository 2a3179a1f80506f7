"""The trial store's durability: one transaction per tick, whatever stops the writer.

- A recording ``cuas run`` killed with SIGKILL mid-trial keeps every tick it committed, each whole:
  its samples, interventions and tick count are those of an uninterrupted run of the same seed,
  tick by tick, up to the last committed tick, and nothing of a later tick.
- A tick whose commit fails half-way (a fault injected in the database: a trigger that aborts one
  of the tick's statements) leaves none of its rows visible, every earlier tick whole, and the
  store readable and writable.
"""

from __future__ import annotations

import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from gcs.store import DB_NAME, TrialStore
from tests.gcs.test_signals import descendants, end_leftovers

PAUSE_AT = 150  # the killed run's script pauses its lockstep clock there: still mid-trial however late the kill
KILL_AFTER = 30  # committed ticks seen before the kill
SAMPLE_COLS = "tick, drone, obs, action, reward, next_obs, done, source, reward_h"


def _ro(path: Path) -> sqlite3.Connection:
    return sqlite3.connect(f"file:{path}?mode=ro", uri=True, timeout=5.0)


def _committed_ticks(path: Path) -> int:
    """The trial's tick count as another reader sees it (0 while there is no store or no trial yet)."""
    if not path.exists():
        return 0
    try:
        con = _ro(path)
        try:
            return int(con.execute("SELECT COALESCE(MAX(ticks), 0) FROM trials").fetchone()[0])
        finally:
            con.close()
    except sqlite3.Error:  # the file is there but not its tables yet
        return 0


def _record(path: Path) -> dict:
    con = _ro(path)
    try:
        return {
            "integrity": con.execute("PRAGMA integrity_check").fetchone()[0],
            "trials": con.execute("SELECT id, ticks, outcome FROM trials ORDER BY id").fetchall(),
            "samples": con.execute(f"SELECT {SAMPLE_COLS} FROM samples ORDER BY tick, drone, rowid").fetchall(),
            "interventions": con.execute(
                "SELECT tick, command, drone, kind FROM interventions ORDER BY rowid"
            ).fetchall(),
            "demonstrations": con.execute("SELECT start_tick, stop_tick FROM demonstrations").fetchall(),
        }
    finally:
        con.close()


def _cuas_run(tmp_path: Path, name: str, *extra: str) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "gcs", "run", "--scenario", "default", "--seed", "0"]
    cmd += ["--record", str(tmp_path / name), "--quiet", *extra]
    err = open(tmp_path / f"{name}.err", "w")
    try:
        return subprocess.Popen(
            cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=err, start_new_session=True
        )
    finally:
        err.close()


@pytest.mark.integration
@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="needs Linux /proc")
def test_sigkill_mid_trial_keeps_every_committed_tick_whole(tmp_path):
    script = tmp_path / "pause.cuas"
    script.write_text(f"@{PAUSE_AT} pause\n")
    db = tmp_path / "killed" / DB_NAME
    ref = _cuas_run(tmp_path, "ref", "--max-ticks", str(PAUSE_AT + 10))  # the same seed, uninterrupted
    run = _cuas_run(tmp_path, "killed", "--script", str(script))
    kids: set[int] = set()
    try:
        seen = 0
        deadline = time.monotonic() + 120.0
        while time.monotonic() < deadline and run.poll() is None:
            kids |= descendants(run.pid)
            seen = _committed_ticks(db)
            if seen >= KILL_AFTER or "paused" in (tmp_path / "killed.err").read_text():
                break
            time.sleep(0.02)
        alive_at_kill = run.poll() is None
        run.send_signal(signal.SIGKILL)  # while it records, as fast as the lockstep link goes
        run.wait(10)
        assert alive_at_kill, (
            "cuas run ended before it could be killed: " + (tmp_path / "killed.err").read_text()[-800:]
        )
        assert ref.wait(120) == 0, (tmp_path / "ref.err").read_text()[-800:]
    finally:
        for p in (run, ref):
            if p.poll() is None:
                p.kill()
                p.wait(10)
        end_leftovers(kids)
    assert run.returncode == -signal.SIGKILL
    assert seen >= KILL_AFTER, f"a reader saw {seen} committed ticks before the kill: the ticks are not committed"
    got, want = _record(db), _record(tmp_path / "ref" / DB_NAME)
    assert got["integrity"] == "ok"
    ((_, k, outcome),) = got["trials"]
    assert outcome is None  # killed mid-trial: no outcome
    assert seen <= k <= PAUSE_AT  # every tick a reader saw committed is still there
    # samples of tick t are written with tick t + 1: after k ticks, those of ticks 1..k-1, each whole
    before = [r for r in want["samples"] if r[0] < k]
    assert before, "the reference run recorded no samples"
    assert [r for r in got["samples"] if r[0] >= k] == [], "samples of a tick that was not committed"
    ticks = sorted({r[0] for r in before})
    assert sorted({r[0] for r in got["samples"]}) == ticks  # no tick missing
    for t in ticks:  # tick by tick: every drone's row of it, as the uninterrupted run records it
        assert [r for r in got["samples"] if r[0] == t] == [r for r in before if r[0] == t], f"tick {t}"
    assert got["samples"] == before
    # the pause is an intervention of tick PAUSE_AT: there exactly when that tick was committed
    assert got["interventions"] == ([(PAUSE_AT, "pause", None, "pause")] if k == PAUSE_AT else [])
    assert got["demonstrations"] == []


# -- a tick's commit failing half-way ------------------------------------------------------------

N = 4  # drones, so samples per tick
FAIL_TICK = 4

# a fault in the database, in the middle of tick FAIL_TICK's transaction: each trigger aborts one of its statements
FAULTS = {
    "third sample": f"BEFORE INSERT ON samples WHEN NEW.tick = {FAIL_TICK} AND NEW.drone = 2",
    "intervention": f"BEFORE INSERT ON interventions WHEN NEW.tick = {FAIL_TICK}",
    "demo start": f"BEFORE INSERT ON demonstrations WHEN NEW.start_tick = {FAIL_TICK}",
    "tick count": f"BEFORE UPDATE OF ticks ON trials WHEN NEW.ticks = {FAIL_TICK}",
}


def _add_tick(rec, t: int) -> None:
    obs = np.stack([np.array([t, i, 0.5]) for i in range(N)])
    rec.add_samples(t, np.arange(N), obs, np.full((N, 2), 0.1 * t), np.full(N, -1.0), obs + 1, False, "operator")
    rec.add_intervention(t, f"vel 1 0.5 {t}", "vel", 1, wall_time=1000.0 + t)
    if t == FAIL_TICK:
        rec.demo_start(t)


def _visible(root: Path) -> dict:
    """What a fresh reader of the store sees."""
    with TrialStore.open(root) as store:
        (trial,) = store.trials()
        s = store.samples(trial.id)
        return {
            "ticks": trial.ticks,
            "outcome": trial.outcome,
            "samples": list(zip(s.tick.tolist(), s.drone.tolist(), s.obs[:, 0].tolist())),
            "interventions": [(i["tick"], i["command"]) for i in store.interventions(trial.id)],
            "demonstrations": store.demonstrations(trial.id),
        }


def _whole(ticks: int, stop: int | None = None) -> dict:
    """Ticks 1..``ticks`` as ``_add_tick`` made them (the demonstration stopped at ``stop``)."""
    return {
        "samples": [(t, i, float(t)) for t in range(1, ticks + 1) for i in range(N)],
        "interventions": [(t, f"vel 1 0.5 {t}") for t in range(1, ticks + 1)],
        "demonstrations": [{"start_tick": FAIL_TICK, "stop_tick": stop}] if ticks >= FAIL_TICK else [],
    }


@pytest.mark.parametrize("fault", FAULTS, ids=list(FAULTS))
def test_a_tick_failing_half_way_leaves_none_of_its_rows(tmp_path, fault):
    with TrialStore(tmp_path) as store:
        rec = store.begin_trial(scenario="default", seed=1)
        for t in range(1, FAIL_TICK):
            _add_tick(rec, t)
            rec.end_tick(t)
        injector = sqlite3.connect(tmp_path / DB_NAME, isolation_level=None)
        try:
            injector.execute(f"CREATE TRIGGER fault {FAULTS[fault]} BEGIN SELECT RAISE(ABORT, 'injected fault'); END")
            _add_tick(rec, FAIL_TICK)
            with pytest.raises(sqlite3.DatabaseError, match="injected fault"):
                rec.end_tick(FAIL_TICK)
            # none of the failed tick's rows, every earlier tick whole, to another reader and to the writer
            assert _visible(tmp_path) == {"ticks": FAIL_TICK - 1, "outcome": None, **_whole(FAIL_TICK - 1)}
            assert store.sample_counts(rec.trial_id)["operator"] == N * (FAIL_TICK - 1)
            assert len(store.interventions(rec.trial_id)) == FAIL_TICK - 1
            assert injector.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
            injector.execute("DROP TRIGGER fault")
        finally:
            injector.close()
        # still usable: the fault gone, the tick is committed whole (once), and the trial goes on
        rec.end_tick(FAIL_TICK)
        assert _visible(tmp_path) == {"ticks": FAIL_TICK, "outcome": None, **_whole(FAIL_TICK)}
        _add_tick(rec, FAIL_TICK + 1)
        rec.end_tick(FAIL_TICK + 1)
        rec.finish("success", FAIL_TICK + 1)
        assert _visible(tmp_path) == {
            "ticks": FAIL_TICK + 1,
            "outcome": "success",
            **_whole(FAIL_TICK + 1, FAIL_TICK + 1),
        }
        other = store.begin_trial(scenario="decoy")
        other.finish("defeat", 0)
        assert [t.outcome for t in store.trials()] == ["success", "defeat"]
