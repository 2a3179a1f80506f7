"""Detection logs of a simulated trial: what a replay of the estimator needs (docs/design.md, section 5).

``DetectionLogWriter(path)`` writes, at every ``write_tick(world)``:

- ``path``: one JSON line per sensor scan, exactly the input format of ``cuas track``
  (``t, sensor_id, sensor_kind, sensor_pos, detections[{pos, payload?}]``);
- ``<stem>.allies.jsonl``: one line per tick, the allies' own telemetry that friend-or-foe needs
  in a replay: ``{"t", "allies": [[x, y], ...]}`` (functional allies only);
- ``<stem>.truth.jsonl``: one line per tick, the truth for scoring, never for the tracker:
  ``{"t", "enemies": [{"index", "pos", "payload", "gcs_controlled"}],
  "scans": [{"sensor_id", "causes": [{"kind": "ally|enemy|clutter", "index"}]}]}`` (the causes
  in the same order as the detections of the same scan line).

``<stem>`` is ``path`` without its ``.jsonl`` suffix. Lines are flushed per tick, so a killed
trial leaves complete ticks behind.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TextIO

from sim_vehicles.errors import UserError


def sibling(path: str | Path, kind: str) -> Path:
    """``trial.jsonl`` -> ``trial.<kind>.jsonl``."""
    p = Path(path)
    stem = p.name[: -len(".jsonl")] if p.name.endswith(".jsonl") else p.name
    return p.with_name(f"{stem}.{kind}.jsonl")


class DetectionLogWriter:
    """Writes the detection, ally-telemetry and truth logs of a ``World``, tick by tick."""

    def __init__(
        self, path: str | Path, truth_path: str | Path | None = None, allies_path: str | Path | None = None
    ) -> None:
        self.path = Path(path)
        self.truth_path = Path(truth_path) if truth_path is not None else sibling(path, "truth")
        self.allies_path = Path(allies_path) if allies_path is not None else sibling(path, "allies")
        self._files: list[TextIO] = []
        try:
            self._det = self._open(self.path)
            self._truth = self._open(self.truth_path)
            self._allies = self._open(self.allies_path)
        except OSError as exc:
            self.close()
            raise UserError(f"{exc.filename}: cannot write ({exc.strerror})") from None
        self.ticks = 0
        self.scans = 0

    def _open(self, p: Path) -> TextIO:
        f = open(p, "w", encoding="utf-8")
        self._files.append(f)
        return f

    def write_tick(self, world) -> None:
        """Append the current detections of ``world`` (a ``sim_vehicles.world.World``)."""
        det = world.detections
        t = float(det.t_s)
        scans = list(det.scans())
        for s in scans:
            self._det.write(json.dumps(s) + "\n")
        e = world.enemies
        flying = e.functional & (e.launch_tick <= world.tick)
        enemies = [
            {
                "index": int(j),
                "pos": [float(e.pos_m[j, 0]), float(e.pos_m[j, 1])],
                "payload": int(e.payload[j]),
                "gcs_controlled": bool(e.gcs_controlled[j]),
            }
            for j in range(e.pos_m.shape[0])
            if flying[j]
        ]
        truth = {
            "t": t,
            "enemies": enemies,
            "scans": [{"sensor_id": r["sensor_id"], "causes": r["causes"]} for r in det.truth_records()],
        }
        self._truth.write(json.dumps(truth) + "\n")
        a = world.allies
        allies = [[float(a.pos_m[i, 0]), float(a.pos_m[i, 1])] for i in range(a.pos_m.shape[0]) if a.functional[i]]
        self._allies.write(json.dumps({"t": t, "allies": allies}) + "\n")
        for f in self._files:
            f.flush()
        self.ticks += 1
        self.scans += len(scans)

    def close(self) -> None:
        for f in self._files:
            f.close()
        self._files = []

    def __enter__(self) -> DetectionLogWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
