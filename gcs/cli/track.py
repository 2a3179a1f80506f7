"""``cuas track``: replay a detection log (docs/design.md, section 5) through the estimator.

Reads scans in time order, steps ``estimator.tracker.Tracker`` once per distinct ``t`` and
writes one track line per ``t``. Ally positions for friend-or-foe come from a telemetry log
(``--allies``; by default ``<stem>.allies.jsonl`` next to the detections when it exists). With
``--truth`` (``<stem>.truth.jsonl``, as ``cuas swarm --detections-log`` writes it) the run is
scored: mean GOSPA, RMSE, false and missed rates (``estimator.metrics.Scorer``).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np

from gcs.cli import emit_json
from sim_vehicles.config import from_mapping
from sim_vehicles.errors import ConfigError, UserError


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--detections", required=True, metavar="FILE.jsonl", help="detection log, one scan per line")
    p.add_argument("--out", required=True, metavar="FILE.jsonl", help="track log to write ('-' for stdout)")
    p.add_argument(
        "--config",
        metavar="FILE.yaml",
        help="YAML with 'estimator:' (tracker) and 'params:' (sensor parameters, Table I by default)",
    )
    p.add_argument(
        "--allies",
        metavar="FILE.jsonl",
        help="ally telemetry log {t, allies: [[x, y], ...]} (default: <stem>.allies.jsonl if it exists)",
    )
    p.add_argument("--no-allies", action="store_true", help="no ally telemetry: friend-or-foe off")
    p.add_argument("--truth", metavar="FILE.jsonl", help="truth log to score the tracks against")
    p.add_argument("--skip-bad", action="store_true", help="count and skip bad lines instead of stopping")
    p.add_argument("--confirmed-only", action="store_true", help="write confirmed tracks only")
    p.add_argument("--json", action="store_true", help="print a summary as one JSON object")


def _sibling(path: str, kind: str) -> Path:
    # deferred: loaded when the subcommand runs (its --help and bad flags answer at once)
    from sim_vehicles.detlog import sibling

    return sibling(path, kind)


def run(args: argparse.Namespace) -> int:
    # deferred: loaded when the subcommand runs (its --help and bad flags answer at once)
    # deferred: loaded when the subcommand runs (its --help and bad flags answer at once)
    # deferred: loaded when the subcommand runs (its --help and bad flags answer at once)
    from estimator.config import load_tracker_config
    from estimator.logs import AllyTrack, ReadStats, read_keyed, read_scans, ticks, track_line
    from estimator.metrics import Scorer
    from estimator.tracker import Tracker
    from sim_vehicles.params import WorldParams

    cfg, params_map = load_tracker_config(args.config)
    try:
        params = from_mapping(WorldParams, params_map, "params")
    except ConfigError as exc:
        raise ConfigError(f"{args.config}: {exc}") from None
    if not Path(args.detections).exists():
        raise UserError(f"{args.detections}: no such file")
    allies = None
    ap = args.allies or (_sibling(args.detections, "allies") if _sibling(args.detections, "allies").exists() else None)
    telemetry = AllyTrack(ap) if ap is not None else None
    if not args.no_allies:
        allies = telemetry
    scorer = truth = None
    if args.truth:
        t_times, t_recs = read_keyed(args.truth, "enemies")
        truth = {float(t): r for t, r in zip(t_times, t_recs)}
        scorer = Scorer()

    tracker = Tracker(cfg, params)
    stats = ReadStats()
    # --out is written to a hidden file beside it and renamed when the whole log has been read, so a
    # bad log leaves no half-written output and an older output untouched
    out = sys.stdout if args.out == "-" else None
    tmp_path = None
    if out is None:
        target = Path(args.out)
        tmp_path = target.with_name(f".{target.name}.part")
        try:
            out = open(tmp_path, "w", encoding="utf-8")
        except OSError as exc:
            raise UserError(f"{args.out}: cannot write ({exc.strerror})") from None
    n_ticks = 0
    complete = False
    try:
        for t, scans in ticks(read_scans(args.detections, args.skip_bad, stats)):
            ally_pos = allies.at(t) if allies is not None else np.zeros((0, 2))
            tracks = tracker.step(t, scans, ally_pos)
            shown = tracks.confirmed_only() if args.confirmed_only else tracks
            out.write(json.dumps(track_line(shown)) + "\n")
            n_ticks += 1
            if scorer is not None and t in truth:
                truth_allies = telemetry.at(t) if telemetry is not None else ally_pos
                _score(scorer, tracks.confirmed_only(), truth[t], scans, truth_allies, tracker.last_detection_track)
        complete = True
    finally:
        if out is not sys.stdout:
            out.close()
            if complete:
                os.replace(tmp_path, args.out)
            else:
                tmp_path.unlink(missing_ok=True)
        else:
            out.flush()
    summary = {
        "lines": stats.lines,
        "scans": stats.scans,
        "ticks": n_ticks,
        "bad_lines": stats.bad_lines,
        "bad_detections": tracker.stats.bad_detections,
        "friendly_detections": tracker.stats.friendly_detections,
        "tracks_started": tracker.stats.births,
        "confirmed_at_end": int(tracker.tracks.confirmed.sum()),
    }
    if scorer is not None:
        summary.update(
            {k: (None if isinstance(v, float) and v != v else v) for k, v in scorer.figures().items() if k != "ticks"}
        )
    for msg in stats.first_errors:
        print(f"cuas track: skipped {msg}", file=sys.stderr)
    if args.json:
        emit_json(summary)
    elif args.out != "-":
        print(
            " ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in summary.items()),
            file=sys.stderr,
        )
    return 0


def _score(scorer, confirmed, rec: dict, scans, ally_pos, det_track) -> None:
    """Score one tick from a truth record (enemies, and per scan the causes of its detections).

    ``det_track`` (the tracker's per-detection assignment) scores friend-or-foe by cause when
    every scan of the tick has its causes in the truth log."""
    try:
        en = rec["enemies"]
        enemy_pos = np.array([e["pos"] for e in en], dtype=float).reshape(-1, 2)
        enemy_index = np.array([e["index"] for e in en], dtype=np.int64)
        enemy_payload = np.array([e.get("payload", -1) for e in en], dtype=np.int64)
        enemy_gcs = np.array([bool(e.get("gcs_controlled", False)) for e in en])
        causes = {s["sensor_id"]: s["causes"] for s in rec.get("scans", [])}
    except (KeyError, TypeError, ValueError) as exc:
        raise UserError(f"truth log: bad record at t={rec.get('t')}: {exc}") from None
    pos, kind, index = [], [], []
    names = {"ally": 0, "enemy": 1, "clutter": 2}
    complete = True
    for s in scans:
        cs = causes.get(s.sensor_id)
        if cs is None or len(cs) != len(s):
            complete = False
            continue
        pos.append(s.pos_m)
        kind.extend(names.get(c.get("kind"), 2) for c in cs)
        index.extend(int(c.get("index", -1)) for c in cs)
    det_pos = np.concatenate(pos) if pos else np.zeros((0, 2))
    scorer.add(
        confirmed,
        enemy_pos,
        enemy_index,
        enemy_payload,
        enemy_gcs,
        ally_pos,
        det_pos,
        np.array(kind, dtype=np.int64),
        np.array(index, dtype=np.int64),
        det_track if complete else None,
    )
