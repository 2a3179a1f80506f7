"""Bad input at every door of ``cuas``: one line naming what was wrong, exit code 2, no traceback,
nothing half-written. One case per row of the bad-input table in ``docs/reliability.md``.

Each case runs ``gcs.cli.main`` in this process (fast) with the files it needs in a temporary
directory, and checks the one-line error, the exit code and that no output was left behind.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from gcs.cli import main

DET_OK = '{"t": 1.0, "sensor_id": "gr-1", "sensor_kind": "ground_radar", "sensor_pos": [0, 0], "detections": []}\n'


@dataclass
class Case:
    id: str
    argv: list[str]
    expect: list[str]  # substrings of the one-line error
    files: dict[str, str | bytes] = field(default_factory=dict)
    absent: list[str] = field(default_factory=list)  # must not exist afterwards
    untouched: dict[str, str] = field(default_factory=dict)  # must keep this content afterwards


CASES = [
    # configuration: scenario files
    Case(
        "scenario-unknown-key",
        ["eval", "--scenario", "s.yaml", "--episodes", "1", "--no-progress"],
        ["s.yaml", "allies.colour", "unknown key"],
        {"s.yaml": "description: x\nallies:\n  count: [3, 4]\n  colour: red\n"},
    ),
    Case(
        "scenario-out-of-range",
        ["eval", "--scenario", "s.yaml", "--episodes", "1", "--no-progress"],
        ["allies.count", "outside"],
        {"s.yaml": "description: x\nallies:\n  count: [0, 4]\n"},
    ),
    Case(
        "scenario-bad-yaml",
        ["eval", "--scenario", "s.yaml", "--episodes", "1", "--no-progress"],
        ["s.yaml", "invalid YAML", "line 2"],
        {"s.yaml": "allies: [\n"},
    ),
    Case("scenario-unknown-name", ["sim", "--scenario", "nosuch"], ["nosuch", "not one of default, decoy, overloaded"]),
    # configuration: training
    Case(
        "train-config-unknown-key",
        ["train", "--config", "t.yaml", "--out", "run", "--trials", "1", "--link", "inproc"],
        ["advise", "unknown key"],
        {"t.yaml": "advise: 0.2\n"},
        absent=["run"],
    ),
    Case(
        "train-config-out-of-range",
        ["train", "--config", "t.yaml", "--out", "run", "--trials", "1", "--link", "inproc"],
        ["advice", "2.0", "outside"],
        {"t.yaml": "advice: 2.0\n"},
        absent=["run"],
    ),
    Case("train-resume-no-checkpoint", ["train", "--resume", "empty"], ["empty", "last.pt"], {"empty/.keep": ""}),
    # command-line arguments
    Case("cli-episodes-zero", ["eval", "--episodes", "0"], ["--episodes 0", "at least 1"]),
    Case("cli-bad-choice", ["eval", "--tactic", "foo"], ["--tactic", "invalid choice"]),
    Case("cli-bad-address", ["swarm", "--gcs", "nohost"], ["--gcs", "HOST:PORT"]),
    Case("cli-bad-speedup", ["swarm", "--speedup", "-1"], ["--speedup", "positive"]),
    Case(
        "cli-train-flag-out-of-range",
        ["train", "--advice", "1.5", "--out", "run", "--trials", "1", "--link", "inproc"],
        ["advice", "1.5", "outside"],
        absent=["run"],
    ),
    # operator commands
    Case(
        "operator-script-unknown-command",
        ["gcs", "--script", "op.cuas", "--no-record"],
        ["op.cuas:1", "unknown command"],
        {"op.cuas": "this is not a command\n"},
    ),
    # detection logs
    Case(
        "detections-unknown-kind",
        ["track", "--detections", "d.jsonl", "--out", "o.jsonl"],
        ["d.jsonl:2", "sensor_kind", "sonar"],
        {"d.jsonl": DET_OK + DET_OK.replace("ground_radar", "sonar").replace("1.0", "2.0")},
        absent=["o.jsonl"],
    ),
    Case(
        "detections-bad-json",
        ["track", "--detections", "d.jsonl", "--out", "o.jsonl"],
        ["d.jsonl:1", "not valid JSON"],
        {"d.jsonl": '{"t": 1.0, "sensor_id": "gr-1"\n'},
        absent=["o.jsonl"],
    ),
    Case(
        "detections-keep-old-output",
        ["track", "--detections", "d.jsonl", "--out", "o.jsonl"],
        ["d.jsonl:1", "not valid JSON"],
        {"d.jsonl": "not json\n", "o.jsonl": '{"t": 0.0, "tracks": []}\n'},
        untouched={"o.jsonl": '{"t": 0.0, "tracks": []}\n'},
    ),
    # checkpoint files
    Case(
        "checkpoint-missing",
        ["eval", "--policy", "nothere.pt", "--episodes", "1", "--no-progress"],
        ["nothere.pt", "no such file"],
    ),
    Case(
        "checkpoint-garbage",
        ["eval", "--policy", "bad.pt", "--episodes", "1", "--no-progress"],
        ["bad.pt", "cannot be read"],
        {"bad.pt": b"garbage\n"},
    ),
    # signing keys and the trial store
    Case("signing-key-short", ["swarm", "--signing-key", "k", "--duration", "0.1"], ["k", "32 bytes"], {"k": b"0123"}),
    Case(
        "signing-key-missing",
        ["gcs", "--signing-key", "nokey", "--no-record", "--connect-timeout", "0.1"],
        ["nokey", "cannot read"],
    ),
    Case(
        "trial-store-missing",
        ["trials", "list", "--record", "nostore"],
        ["no trial store", "nostore"],
        absent=["nostore"],
    ),
]


@pytest.mark.parametrize("case", [pytest.param(c, id=c.id) for c in CASES])
def test_bad_input_is_one_line_exit_2_nothing_half_written(case: Case, tmp_path: Path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for name, content in case.files.items():
        p = tmp_path / name
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(content) if isinstance(content, bytes) else p.write_text(content)
    before = set(os.listdir(tmp_path))
    try:
        code = main(case.argv)
    except SystemExit as exc:  # argparse
        code = exc.code
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip() and "unauthenticated" not in ln]
    assert code == 2, err
    assert "Traceback" not in err
    assert len(lines) == 1, err
    for s in case.expect:
        assert s in lines[0], (s, lines[0])
    for name in case.absent:
        assert not (tmp_path / name).exists(), f"{name} was left behind"
    for name, content in case.untouched.items():
        assert (tmp_path / name).read_text() == content, f"{name} was changed"
    # nothing else appeared next to the inputs (no half-written outputs, no stray stores)
    assert set(os.listdir(tmp_path)) - before == set(), sorted(set(os.listdir(tmp_path)) - before)
