"""``cuas track`` in a subprocess: replay, scoring, formats, bad input and exit codes."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from sim_vehicles.detlog import DetectionLogWriter
from sim_vehicles.scenario import load_scenario
from sim_vehicles.world import AllyActions, World


def cuas(*args, cwd=None):
    return subprocess.run(
        [sys.executable, "-m", "gcs", "track", *map(str, args)], capture_output=True, text=True, timeout=120, cwd=cwd
    )


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    d = tmp_path_factory.mktemp("trial")
    w = World(load_scenario("overloaded"), seed=1)
    path = d / "trial.jsonl"
    with DetectionLogWriter(path) as wr:
        for _ in range(25):
            wr.write_tick(w)
            w.step(AllyActions.hold(w.n_allies, w.n_gr))
    return path


def test_replay_writes_one_line_per_tick_in_the_section_5_format(log, tmp_path):
    out = tmp_path / "tracks.jsonl"
    r = cuas("--detections", log, "--out", out, "--truth", log.with_name("trial.truth.jsonl"), "--json")
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    assert summary["ticks"] == 25 and summary["bad_lines"] == 0
    assert summary["friendly_detections"] > 0  # the ally telemetry next to the log was used
    assert summary["ally_track_ticks"] == 0
    assert summary["false_track_rate"] <= 0.02
    lines = [json.loads(l) for l in out.read_text().splitlines()]
    assert [l["t"] for l in lines] == [float(k) for k in range(1, 26)]
    assert set(lines[-1]) == {"t", "tracks"}
    trk = lines[-1]["tracks"][0]
    assert set(trk) == {"id", "pos", "vel", "payload", "confirmed"}
    assert sum(t["confirmed"] for t in lines[-1]["tracks"]) > 40


def test_without_ally_telemetry_allies_become_tracks(log, tmp_path):
    out = tmp_path / "tracks.jsonl"
    r = cuas("--detections", log, "--out", out, "--no-allies", "--truth", log.with_name("trial.truth.jsonl"), "--json")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["ally_track_ticks"] > 0


def _bad_log(tmp_path, bad_line: str):
    good = {
        "t": 1.0,
        "sensor_id": "gr-1",
        "sensor_kind": "ground_radar",
        "sensor_pos": [2000.0, 3000.0],
        "detections": [{"pos": [2510.3, 3390.8]}, {"pos": [1200.0, 2000.5], "payload": 3}],
    }
    p = tmp_path / "bad.jsonl"
    p.write_text(json.dumps(good) + "\n" + bad_line + "\n" + json.dumps(dict(good, t=2.0)) + "\n")
    return p


@pytest.mark.parametrize(
    "bad_line, message",
    [
        (
            '{"t": 2.0, "sensor_id": "gr-1", "sensor_kind": "ground_radar", "sensor_pos": [0, 0]}',
            "missing field 'detections'",
        ),
        (
            '{"t": 2.0, "sensor_id": "x", "sensor_kind": "eo", "sensor_pos": [0, 0], "detections": [{"pos": [NaN, 1]}]}',
            "not a finite number",
        ),
        (
            '{"t": 2.0, "sensor_id": "x", "sensor_kind": "lidar", "sensor_pos": [0, 0], "detections": []}',
            "unknown kind",
        ),
        (
            '{"t": 0.5, "sensor_id": "x", "sensor_kind": "eo", "sensor_pos": [0, 0], "detections": []}',
            "time goes backwards",
        ),
    ],
)
def test_bad_line_stops_with_its_number_or_is_skipped(tmp_path, bad_line, message):
    p = _bad_log(tmp_path, bad_line)
    out = tmp_path / "o.jsonl"
    r = cuas("--detections", p, "--out", out, "--no-allies")
    assert r.returncode == 2
    assert "bad.jsonl:2:" in r.stderr and message in r.stderr
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1
    r = cuas("--detections", p, "--out", out, "--no-allies", "--skip-bad", "--json")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["bad_lines"] == 1
    assert len(out.read_text().splitlines()) == 2


def test_missing_file_and_bad_config_exit_2(tmp_path):
    r = cuas("--detections", tmp_path / "nope.jsonl", "--out", tmp_path / "o.jsonl")
    assert r.returncode == 2 and "no such file" in r.stderr
    cfg = tmp_path / "c.yaml"
    cfg.write_text("estimator:\n  gate_chi2: -3\n")
    p = _bad_log(tmp_path, "")
    r = cuas("--detections", p, "--out", tmp_path / "o.jsonl", "--config", cfg)
    assert r.returncode == 2 and "estimator.gate_chi2" in r.stderr


def test_config_file_sets_tracker_and_sensor_parameters(tmp_path, log):
    cfg = tmp_path / "c.yaml"
    cfg.write_text("estimator:\n  confirm_m: 3\n  confirm_n: 3\n  motion_model: imm\nparams:\n  d_de_m: 12.0\n")
    r = cuas("--detections", log, "--out", tmp_path / "o.jsonl", "--config", cfg, "--json")
    assert r.returncode == 0, r.stderr
    first = json.loads((tmp_path / "o.jsonl").read_text().splitlines()[1])
    assert not any(t["confirmed"] for t in first["tracks"])  # 3 of 3: nothing confirmed at the second tick
