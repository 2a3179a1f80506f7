"""``ScanList`` builds its ``Scan`` objects on first read; every way of reading sees the same scans."""

import copy
import pickle

import numpy as np

from estimator.tracker import Tracker
from sim_vehicles.scans import ScanList


def _make(ids=("dr-1", "eo-1", "gr-1")):
    pos = np.arange(12.0).reshape(6, 2) * 10
    return ScanList.from_spans(
        2.0,
        list(ids),
        ["drone_radar", "eo", "ground_radar"],
        np.array([[0.0, 0], [1, 1], [5, 5]]),
        [0, 2, 3],
        [2, 3, 6],
        pos,
        np.array([1, -1, 2, 0, 0, 3]),
    )


def _rows(scans):
    return [(s.sensor_id, s.sensor_kind, s.sensor_pos_m.tolist(), s.pos_m.tolist(), s.payload.tolist()) for s in scans]


def test_scans_are_built_on_first_read_and_the_tracker_reads_only_the_flat_arrays():
    calls = []

    def ids():
        calls.append(1)
        return ["dr-1", "eo-1", "gr-1"]

    s = ScanList.from_spans(
        2.0,
        ids,
        np.array([1, 2, 0]),
        np.array([[0.0, 0], [1, 1], [5, 5]]),
        [0, 2, 3],
        [2, 3, 6],
        np.arange(12.0).reshape(6, 2) * 10,
        np.array([1, -1, 2, 0, 0, 3]),
    )
    Tracker().step(2.0, s, np.zeros((0, 2)))
    assert calls == []  # not built by the tracker
    assert _rows(s) == _rows(_make()) and calls == [1]
    assert _rows(s) == _rows(_make()) and calls == [1]  # built once


def test_every_way_of_reading_gives_the_same_scans():
    want = _rows(_make())
    assert len(_make()) == 3 and bool(_make())
    assert _rows(list(_make())) == want and _rows(tuple(_make())) == want and _rows([*_make()]) == want
    assert _rows([] + _make()) == want and _rows(_make() + []) == want
    assert _make()[2].sensor_id == "gr-1" and _rows(_make()[1:]) == want[1:]
    assert _rows(sorted(_make(), key=lambda x: x.sensor_id)) == sorted(want)
    assert _rows(reversed(_make())) == want[::-1]
    out = []
    out.extend(_make())
    assert _rows(out) == want
    t = pickle.loads(pickle.dumps(_make()))
    assert isinstance(t, ScanList) and _rows(t) == want and t.flat is not None
    assert _rows(copy.deepcopy(_make())) == want
    assert repr(_make()).startswith("[Scan(")


def test_a_change_builds_the_scans_then_drops_the_flat_arrays():
    s = _make()
    s.pop()
    assert s.flat is None and [x.sensor_id for x in s] == ["dr-1", "eo-1"]
