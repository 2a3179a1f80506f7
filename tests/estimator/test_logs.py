"""Detection logs: the writer (sim_vehicles.detlog) and the parser (estimator.logs) round-trip."""

from __future__ import annotations

import json

import pytest

from estimator.logs import AllyTrack, LogError, ReadStats, parse_scan, read_keyed, read_scans, ticks
from sim_vehicles.detlog import DetectionLogWriter, sibling
from sim_vehicles.scenario import load_scenario
from sim_vehicles.world import AllyActions, World


def _write(tmp_path, n_ticks=5, scenario="decoy"):
    w = World(load_scenario(scenario), seed=3)
    path = tmp_path / "trial.jsonl"
    with DetectionLogWriter(path) as log:
        for _ in range(n_ticks):
            log.write_tick(w)
            w.last_written = len(w.detections)
            w.step(AllyActions.hold(w.n_allies, w.n_gr))
    return path, w


def test_writer_produces_section_5_lines_and_siblings(tmp_path):
    path, _ = _write(tmp_path)
    assert sibling(path, "truth") == tmp_path / "trial.truth.jsonl"
    lines = [json.loads(l) for l in path.read_text().splitlines()]
    assert lines and set(lines[0]) == {"t", "sensor_id", "sensor_kind", "sensor_pos", "detections"}
    for line in lines:
        for d in line["detections"]:
            assert set(d) <= {"pos", "payload"}
    truth = [json.loads(l) for l in (tmp_path / "trial.truth.jsonl").read_text().splitlines()]
    allies = [json.loads(l) for l in (tmp_path / "trial.allies.jsonl").read_text().splitlines()]
    assert len(truth) == len(allies) == 5
    # causes line up with detections, scan by scan
    by_t = {}
    for line in lines:
        by_t.setdefault(line["t"], []).append(line)
    for rec in truth:
        scans = by_t[rec["t"]]
        assert [s["sensor_id"] for s in scans] == [s["sensor_id"] for s in rec["scans"]]
        for s, c in zip(scans, rec["scans"]):
            assert len(s["detections"]) == len(c["causes"])


def test_parser_reads_what_the_writer_wrote(tmp_path):
    path, w = _write(tmp_path)
    stats = ReadStats()
    groups = list(ticks(read_scans(path, stats=stats)))
    assert [t for t, _ in groups] == [1.0, 2.0, 3.0, 4.0, 5.0]
    assert stats.bad_lines == 0 and stats.scans == stats.lines
    assert sum(len(s) for s in groups[-1][1]) == w.last_written
    allies = AllyTrack(tmp_path / "trial.allies.jsonl")
    assert allies.at(5.0).shape == (w.n_allies, 2)
    assert allies.at(0.5).shape == (0, 2)


GOOD = {
    "t": 1.0,
    "sensor_id": "gr-1",
    "sensor_kind": "ground_radar",
    "sensor_pos": [0.0, 0.0],
    "detections": [{"pos": [1.0, 2.0]}, {"pos": [3.0, 4.0], "payload": 3}],
}


def test_parse_a_good_line():
    s = parse_scan(GOOD)
    assert s.pos_m.tolist() == [[1.0, 2.0], [3.0, 4.0]]
    assert s.payload.tolist() == [-1, 3]


@pytest.mark.parametrize(
    "change, message",
    [
        ({"t": None}, "t: expected a number"),
        ({"sensor_kind": "sonar"}, "unknown kind"),
        ({"sensor_pos": [0.0]}, "sensor_pos"),
        ({"detections": [{"pos": [1.0, float("nan")]}]}, "not a finite number"),
        ({"detections": [{"pos": [1.0, 2.0], "payload": 7}]}, "payload"),
        ({"detections": [{}]}, "missing field 'pos'"),
    ],
)
def test_parse_bad_lines(change, message):
    obj = dict(GOOD, **change)
    with pytest.raises(ValueError, match=message):
        parse_scan(obj)
    missing = dict(GOOD)
    del missing["detections"]
    with pytest.raises(ValueError, match="missing field 'detections'"):
        parse_scan(missing)


def test_bad_lines_stop_with_the_line_number_or_are_skipped(tmp_path):
    p = tmp_path / "d.jsonl"
    lines = [
        json.dumps(GOOD),
        '{"t": NaN, "sensor_id": "a", "sensor_kind": "eo", "sensor_pos": [0, 0], "detections": []}',
        json.dumps(dict(GOOD, t=0.5)),
        "not json",
        json.dumps(dict(GOOD, t=2.0)),
    ]
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(LogError, match=r"d.jsonl:2: t: not a finite number"):
        list(read_scans(p))
    stats = ReadStats()
    got = list(read_scans(p, skip_bad=True, stats=stats))
    assert [s.t_s for s in got] == [1.0, 2.0]
    assert stats.bad_lines == 3
    assert "time goes backwards" in stats.first_errors[1]
    assert ":4: not valid JSON" in stats.first_errors[2]


def test_keyed_log_rejects_time_going_backwards(tmp_path):
    p = tmp_path / "a.jsonl"
    p.write_text('{"t": 2, "allies": []}\n{"t": 1, "allies": []}\n')
    with pytest.raises(LogError, match="a.jsonl:2"):
        read_keyed(p, "allies")
