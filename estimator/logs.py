"""Reading and writing the detection and track logs of docs/design.md, section 5 (``cuas track``).

Input: one JSON object per line, one sensor scan each, in time order. A bad line (not JSON, a
missing field, a wrong type, NaN or infinity, an unknown sensor kind, a payload out of 0..3,
a time going backwards) raises ``LogError`` naming the line and what is wrong; with
``skip_bad`` the line is counted and skipped instead.

Ally positions for friend-or-foe come from a separate telemetry log (the section 5 format stays
as it is): one line per tick ``{"t": 12.0, "allies": [[x, y], ...]}``, as written by
``sim_vehicles.detlog.DetectionLogWriter`` next to the detection log
(``trial.jsonl`` -> ``trial.allies.jsonl``); the allies of the latest line with ``t`` not after
a tick are used for that tick.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from sim_vehicles.errors import UserError
from sim_vehicles.scans import SENSOR_KINDS, Scan


class LogError(UserError):
    """A bad line in a log: the message names the file, the line and the problem."""


def _num(v: Any, what: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ValueError(f"{what}: expected a number, got {json.dumps(v)[:40]}")
    f = float(v)
    if not math.isfinite(f):
        raise ValueError(f"{what}: not a finite number ({v})")
    return f


def _xy(v: Any, what: str) -> tuple[float, float]:
    if not isinstance(v, list) or len(v) != 2:
        raise ValueError(f"{what}: expected [x, y], got {json.dumps(v)[:40]}")
    return _num(v[0], f"{what}[0]"), _num(v[1], f"{what}[1]")


def _parse_constant(name: str) -> float:
    return float(name)  # NaN / Infinity parse, then fail the finiteness check with a clear message


def parse_scan(obj: Any) -> Scan:
    """One input line (already decoded) to a ``Scan``; ``ValueError`` says what is wrong."""
    if not isinstance(obj, dict):
        raise ValueError("expected a JSON object")
    for key in ("t", "sensor_id", "sensor_kind", "sensor_pos", "detections"):
        if key not in obj:
            raise ValueError(f"missing field {key!r}")
    t = _num(obj["t"], "t")
    if not isinstance(obj["sensor_id"], str):
        raise ValueError("sensor_id: expected a string")
    kind = obj["sensor_kind"]
    if kind not in SENSOR_KINDS:
        raise ValueError(f"sensor_kind: unknown kind {json.dumps(kind)[:40]} (known: {', '.join(SENSOR_KINDS)})")
    spos = _xy(obj["sensor_pos"], "sensor_pos")
    dets = obj["detections"]
    if not isinstance(dets, list):
        raise ValueError("detections: expected a list")
    pos = np.empty((len(dets), 2))
    payload = np.full(len(dets), -1, dtype=np.int64)
    for k, d in enumerate(dets):
        if not isinstance(d, dict):
            raise ValueError(f"detections[{k}]: expected an object")
        if "pos" not in d:
            raise ValueError(f"detections[{k}]: missing field 'pos'")
        pos[k] = _xy(d["pos"], f"detections[{k}].pos")
        if "payload" in d:
            p = d["payload"]
            if isinstance(p, bool) or not isinstance(p, int) or not 0 <= p <= 3:
                raise ValueError(f"detections[{k}].payload: expected an integer 0..3, got {json.dumps(p)[:40]}")
            payload[k] = p
    return Scan(
        t_s=t, sensor_id=obj["sensor_id"], sensor_kind=kind, sensor_pos_m=np.array(spos), pos_m=pos, payload=payload
    )


@dataclass
class ReadStats:
    lines: int = 0
    scans: int = 0
    bad_lines: int = 0
    first_errors: list[str] = field(default_factory=list)


def read_scans(path: str | Path, skip_bad: bool = False, stats: ReadStats | None = None) -> Iterator[Scan]:
    """The scans of a detection log in order; bad lines raise ``LogError`` or are skipped."""
    stats = stats if stats is not None else ReadStats()
    path = Path(path)
    try:
        f = open(path, encoding="utf-8")
    except OSError as exc:
        raise UserError(f"{path}: cannot read ({exc.strerror})") from None
    last_t = -math.inf
    with f:
        for lineno, line in enumerate(f, start=1):
            stats.lines += 1
            if not line.strip():
                continue
            try:
                try:
                    obj = json.loads(line, parse_constant=_parse_constant)
                except json.JSONDecodeError as exc:
                    raise ValueError(f"not valid JSON ({exc.msg} at column {exc.colno})") from None
                scan = parse_scan(obj)
                if scan.t_s < last_t:
                    raise ValueError(f"t: time goes backwards ({scan.t_s:g} after {last_t:g})")
            except ValueError as exc:
                msg = f"{path}:{lineno}: {exc}"
                if not skip_bad:
                    raise LogError(msg) from None
                stats.bad_lines += 1
                if len(stats.first_errors) < 5:
                    stats.first_errors.append(msg)
                continue
            last_t = scan.t_s
            stats.scans += 1
            yield scan


def ticks(scans: Iterator[Scan]) -> Iterator[tuple[float, list[Scan]]]:
    """Group consecutive scans of the same ``t``."""
    group: list[Scan] = []
    for s in scans:
        if group and s.t_s != group[0].t_s:
            yield group[0].t_s, group
            group = []
        group.append(s)
    if group:
        yield group[0].t_s, group


def read_keyed(path: str | Path, key: str) -> tuple[np.ndarray, list]:
    """A per-tick JSON-lines log (allies or truth): its times (sorted) and the records."""
    path = Path(path)
    times, recs = [], []
    try:
        f = open(path, encoding="utf-8")
    except OSError as exc:
        raise UserError(f"{path}: cannot read ({exc.strerror})") from None
    with f:
        for lineno, line in enumerate(f, start=1):
            if not line.strip():
                continue
            try:
                obj = json.loads(line)
                t = _num(obj["t"], "t")
                if key not in obj:
                    raise ValueError(f"missing field {key!r}")
            except (ValueError, KeyError, TypeError) as exc:
                raise LogError(
                    f"{path}:{lineno}: {exc if isinstance(exc, ValueError) else 'missing field t'}"
                ) from None
            if times and t < times[-1]:
                raise LogError(f"{path}:{lineno}: t: time goes backwards ({t:g} after {times[-1]:g})")
            times.append(t)
            recs.append(obj)
    return np.array(times), recs


class AllyTrack:
    """Ally positions by time from a telemetry log (latest line not after ``t``)."""

    def __init__(self, path: str | Path) -> None:
        self.times, recs = read_keyed(path, "allies")
        self.pos = []
        for r, line in zip(recs, range(1, len(recs) + 1)):
            try:
                a = np.array([_xy(p, "allies[]") for p in r["allies"]], dtype=float).reshape(-1, 2)
            except (ValueError, TypeError) as exc:
                raise LogError(f"{path}: record {line}: {exc}") from None
            self.pos.append(a)

    def at(self, t: float) -> np.ndarray:
        i = int(np.searchsorted(self.times, t, side="right")) - 1
        return self.pos[i] if i >= 0 else np.zeros((0, 2))


def track_line(tracks) -> dict:
    """One output line: ``{"t", "tracks": [{"id", "pos", "vel", "payload", "confirmed"}]}``."""
    return {"t": float(tracks.t_s), "tracks": tracks.records()}
