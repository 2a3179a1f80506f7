"""``cuas trials export`` when there is nothing to export: one line that says why, exit 1, no file."""

from __future__ import annotations

import json

import numpy as np

from gcs.cli import main as cuas
from gcs.store import TrialStore
from policies.demonstrations import load_demonstrations
from tests.gcs.test_store import _record_trial


def _export(tmp_path, capsys, *extra: str) -> tuple[int, str, str]:
    code = cuas(["trials", "export", "--record", str(tmp_path), "--demonstrations", str(tmp_path / "d.npz"), *extra])
    out, err = capsys.readouterr()
    return code, out, err


def test_an_export_of_trials_without_demonstrations_writes_nothing_and_says_why(tmp_path, capsys):
    _record_trial(tmp_path, demo=None)
    _record_trial(tmp_path, demo=None)
    code, out, err = _export(tmp_path, capsys)
    assert code == 1 and out == ""
    (line,) = err.splitlines()  # one line
    assert line.startswith("cuas trials: error: nothing to export from trials 1-2 of ")
    assert str(tmp_path / "trials.sqlite") in line
    assert "none holds a demonstration span ('demo start' ... 'demo stop'" in line
    assert "with operator or expert samples" in line and line.endswith(f"nothing written to {tmp_path / 'd.npz'}")
    assert not (tmp_path / "d.npz").exists()
    # --json: the same line, and nothing on stdout (no object claiming an export)
    code, out, err = _export(tmp_path, capsys, "--json", "--trial", "2")
    assert code == 1 and out == "" and len(err.splitlines()) == 1
    assert "nothing to export from trial 2 of " in err and "it holds no demonstration span" in err
    assert not (tmp_path / "d.npz").exists()


def test_spans_without_samples_of_the_chosen_source_are_named(tmp_path, capsys):
    tid = _record_trial(tmp_path)  # a span (ticks 3-6) of operator and ai samples, no expert one
    code, _, err = _export(tmp_path, capsys, "--source", "expert")
    assert code == 1 and len(err.splitlines()) == 1
    assert f"nothing to export from trial {tid} of " in err
    assert f"with expert samples (trial {tid} has spans, with no expert samples in them)" in err
    assert not (tmp_path / "d.npz").exists()
    with TrialStore.open(tmp_path) as store:
        assert store.demonstration_count(tid, sources=("expert",)) == 0
        assert store.demonstration_count(tid) == 4 == store.demonstration_count(tid, sources=("operator",))
        assert store.demonstration_count(tid, sources=("ai",)) == 8  # drones 1 and 2, ticks 3-6


def test_an_existing_file_is_left_as_it_was(tmp_path, capsys):
    _record_trial(tmp_path, demo=None)
    (tmp_path / "d.npz").write_bytes(b"an earlier export")
    code, _, err = _export(tmp_path, capsys)
    assert code == 1 and "(the file there is left as it was)" in err and len(err.splitlines()) == 1
    assert (tmp_path / "d.npz").read_bytes() == b"an earlier export"


def test_a_demonstration_among_trials_without_one_is_exported(tmp_path, capsys):
    _record_trial(tmp_path, demo=None)
    tid = _record_trial(tmp_path)
    code, out, err = _export(tmp_path, capsys, "--json")
    assert code == 0 and err == ""
    assert json.loads(out) == {
        "out": str(tmp_path / "d.npz"),
        "samples": 4,
        "trials": [1, tid],
        "sources": ["operator", "expert"],
    }
    d = load_demonstrations(tmp_path / "d.npz")
    assert len(d) == 4 and (d.trial == tid).all() and (d.source == "operator").all()
    np.testing.assert_array_equal(d.tick, [3, 4, 5, 6])
