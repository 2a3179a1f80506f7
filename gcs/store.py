"""The trial store: every trial's header, samples, operator interventions and demonstrations.

One SQLite database ``DIR/trials.sqlite`` (``--record DIR``, default ``runs/``) in WAL mode,
append-only per trial. The directory and the file are created when the first trial begins, not
before: a command that fails before a trial starts leaves nothing behind. A ``TrialRecorder`` buffers what one tick produces and ``end_tick``
commits it as one transaction, so a process killed with SIGKILL loses at most the tick in
progress: WAL with ``synchronous=NORMAL`` keeps every committed transaction across a process
crash (only a power cut can roll back the last few).

Samples are one row per (tick, drone): observation, action, reward, next observation, done and
the ``source`` of the command that produced the action (``operator``, ``expert`` or ``ai``), the
tag that routes a sample to the human or the AI buffer. Vectors are stored as little-endian
float64 blobs. Demonstrations are spans of ticks ``[start_tick, stop_tick]`` recorded by
``demo start`` / ``demo stop``; ``export_demonstrations`` writes their samples as an ``.npz``
file that ``load_demonstrations`` reads back (the format is in ``docs/gcs.md``).
"""

from __future__ import annotations

import json
import os
import sqlite3
import time
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from policies.demonstrations import HUMAN_SOURCES, Samples, empty_samples, save_demonstrations
from sim_vehicles.errors import UserError

SOURCES = ("operator", "expert", "ai")
# integer codes of policies.supervision.Source (NONE 0, AI 1, EXPERT 2, OPERATOR 3) -> tag;
# a drone nobody commanded (NONE: it holds) is the system's own doing, so it counts as "ai"
_SOURCE_BY_CODE = np.array(["ai", "ai", "expert", "operator"])
DB_NAME = "trials.sqlite"
SCHEMA_VERSION = 1

_SCHEMA = """
CREATE TABLE IF NOT EXISTS trials (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    scenario TEXT NOT NULL,
    seed INTEGER,
    tactic TEXT,
    policy TEXT,
    outcome TEXT,
    ticks INTEGER NOT NULL DEFAULT 0,
    started_at TEXT NOT NULL,
    ended_at TEXT,
    tlog_path TEXT,
    pid INTEGER,
    info TEXT NOT NULL DEFAULT '{}'
);
CREATE TABLE IF NOT EXISTS samples (
    trial_id INTEGER NOT NULL REFERENCES trials(id),
    tick INTEGER NOT NULL,
    drone INTEGER NOT NULL,
    obs BLOB NOT NULL,
    action BLOB NOT NULL,
    reward REAL NOT NULL,
    next_obs BLOB NOT NULL,
    done INTEGER NOT NULL,
    source TEXT NOT NULL CHECK (source IN ('operator', 'expert', 'ai')),
    reward_h REAL NOT NULL DEFAULT 0
);
CREATE INDEX IF NOT EXISTS samples_trial_tick ON samples(trial_id, tick);
CREATE TABLE IF NOT EXISTS interventions (
    trial_id INTEGER NOT NULL REFERENCES trials(id),
    tick INTEGER NOT NULL,
    wall_time REAL NOT NULL,
    command TEXT NOT NULL,
    drone INTEGER,
    kind TEXT NOT NULL
);
CREATE INDEX IF NOT EXISTS interventions_trial ON interventions(trial_id, tick);
CREATE TABLE IF NOT EXISTS demonstrations (
    trial_id INTEGER NOT NULL REFERENCES trials(id),
    start_tick INTEGER NOT NULL,
    stop_tick INTEGER
);
"""


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="milliseconds")


def _blob(x: np.ndarray) -> bytes:
    return np.ascontiguousarray(x, dtype="<f8").tobytes()


def _rows(x: np.ndarray) -> list[bytes]:
    """One float64 blob per row of a (K, D) array."""
    x = np.ascontiguousarray(x, dtype="<f8")
    step = x.shape[1] * 8
    whole = x.tobytes()
    return [whole[i : i + step] for i in range(0, len(whole), step)] if step else [b""] * x.shape[0]


def _vec(b: bytes) -> np.ndarray:
    return np.frombuffer(b, dtype="<f8")


@dataclass(frozen=True, kw_only=True)
class TrialInfo:
    """One row of the ``trials`` table (``outcome`` is None while running or if killed)."""

    id: int
    scenario: str
    seed: int | None
    tactic: str | None
    policy: str | None
    outcome: str | None
    ticks: int
    started_at: str
    ended_at: str | None
    tlog_path: str | None
    info: dict

    def as_dict(self) -> dict:
        return asdict(self)


def _stack(blobs: Sequence[bytes], what: str) -> np.ndarray:
    rows = [_vec(b) for b in blobs]
    dims = {r.shape[0] for r in rows}
    if len(dims) > 1:
        raise UserError(f"the selected samples mix {what} sizes {sorted(dims)}: export one kind of trial at a time")
    return np.stack(rows) if rows else np.zeros((0, 0))


def _connect(path: Path) -> sqlite3.Connection:
    con = sqlite3.connect(path, isolation_level=None, timeout=10.0, check_same_thread=False)
    con.execute("PRAGMA journal_mode=WAL")
    con.execute("PRAGMA synchronous=NORMAL")
    con.execute("PRAGMA busy_timeout=10000")
    # no checkpoint inside a tick's commit (a 10 ms stall every 1000 pages): the recorder
    # checkpoints when a trial finishes, and SQLite when the last connection closes
    con.execute("PRAGMA wal_autocheckpoint=0")
    return con


class TrialStore:
    """The store under one directory. ``TrialStore(DIR)`` writes it; ``TrialStore.open`` reads an existing one.

    ``TrialStore(DIR)`` opens an existing store at once (a file that is not a store is a
    ``UserError`` there) but creates a missing one only at the first ``begin_trial``; until
    then it checks that it could (a ``UserError`` if not) and reads as an empty store.
    """

    def __init__(self, root: str | Path = "runs", *, create: bool = True) -> None:
        self.root = Path(root)
        self.path = self.root / DB_NAME
        self._create = create
        self._con: sqlite3.Connection | None = None
        self._empty: sqlite3.Connection | None = None
        if self.path.exists():
            self._open()
        elif not create:
            raise UserError(f"no trial store at {self.path} (record one with --record {self.root})")
        else:
            self._check_creatable()

    def _check_creatable(self) -> None:
        """A directory that could never hold the store is an error now, before anything starts."""
        where = self.root
        while not where.exists() and where != where.parent:
            where = where.parent
        why = None
        if not where.is_dir():
            why = "Not a directory" if where == self.root else f"{where} is not a directory"
        elif not os.access(where, os.W_OK | os.X_OK):
            why = "Permission denied" if where == self.root else f"{where} is not writable"
        if why is not None:
            raise UserError(f"cannot create the trial store directory {self.root} ({why})")

    def _open(self) -> sqlite3.Connection:
        con = None
        try:
            con = _connect(self.path)
            if self._create:
                con.executescript(_SCHEMA)
                con.execute(f"PRAGMA user_version={SCHEMA_VERSION}")
            version = con.execute("PRAGMA user_version").fetchone()[0]
        except sqlite3.DatabaseError as exc:
            if con is not None:
                con.close()
            raise UserError(f"{self.path}: not a trial store ({exc})") from None
        if version != SCHEMA_VERSION:
            con.close()
            raise UserError(f"{self.path}: not a trial store (schema version {version}, expected {SCHEMA_VERSION})")
        self._con = con
        return con

    def _writer(self) -> sqlite3.Connection:
        """The connection, creating the directory and the database on first use."""
        if self._con is not None:
            return self._con
        try:
            self.root.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise UserError(f"cannot create the trial store directory {self.root} ({exc.strerror})") from None
        return self._open()

    def _db(self) -> sqlite3.Connection:
        """The connection to read from: the store's, or while it is not created an empty one in memory."""
        if self._con is not None:
            return self._con
        if self.path.exists():  # another process created it meanwhile
            return self._open()
        if self._empty is None:
            self._empty = sqlite3.connect(":memory:", isolation_level=None, check_same_thread=False)
            self._empty.executescript(_SCHEMA)
        return self._empty

    @classmethod
    def open(cls, root: str | Path = "runs") -> TrialStore:
        """Open an existing store for reading; a missing store is a ``UserError``."""
        return cls(root, create=False)

    def close(self) -> None:
        for con in (self._con, self._empty):
            if con is not None:
                con.close()
        self._con = self._empty = None

    def __enter__(self) -> TrialStore:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    # -- writing --------------------------------------------------------------------------

    def begin_trial(
        self,
        *,
        scenario: str,
        seed: int | None = None,
        tactic: str | None = None,
        policy: str | None = None,
        tlog_path: str | Path | None = None,
        info: dict | None = None,
    ) -> TrialRecorder:
        """Insert the trial's header (committed at once) and return its recorder.

        The first trial creates the store's directory and database."""
        con = self._writer()
        cur = con.execute(
            "INSERT INTO trials (scenario, seed, tactic, policy, started_at, tlog_path, pid, info)"
            " VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
            (
                scenario,
                seed,
                tactic,
                policy,
                _now(),
                None if tlog_path is None else str(tlog_path),
                os.getpid(),
                json.dumps(info or {}),
            ),
        )
        return TrialRecorder(con, int(cur.lastrowid))

    # -- reading --------------------------------------------------------------------------

    def _info(self, row: tuple) -> TrialInfo:
        return TrialInfo(
            id=row[0],
            scenario=row[1],
            seed=row[2],
            tactic=row[3],
            policy=row[4],
            outcome=row[5],
            ticks=row[6],
            started_at=row[7],
            ended_at=row[8],
            tlog_path=row[9],
            info=json.loads(row[10] or "{}"),
        )

    _COLS = "id, scenario, seed, tactic, policy, outcome, ticks, started_at, ended_at, tlog_path, info"

    def trials(self) -> list[TrialInfo]:
        rows = self._db().execute(f"SELECT {self._COLS} FROM trials ORDER BY id").fetchall()
        return [self._info(r) for r in rows]

    def trial(self, trial_id: int) -> TrialInfo:
        row = self._db().execute(f"SELECT {self._COLS} FROM trials WHERE id = ?", (int(trial_id),)).fetchone()
        if row is None:
            raise UserError(f"no trial {trial_id} in {self.path}")
        return self._info(row)

    def interventions(self, trial_id: int) -> list[dict]:
        rows = (
            self._db()
            .execute(
                "SELECT tick, wall_time, command, drone, kind FROM interventions WHERE trial_id = ? ORDER BY rowid",
                (int(trial_id),),
            )
            .fetchall()
        )
        return [dict(tick=r[0], wall_time=r[1], command=r[2], drone=r[3], kind=r[4]) for r in rows]

    def demonstrations(self, trial_id: int) -> list[dict]:
        """Spans ``[start_tick, stop_tick]``; ``stop_tick`` is None if the trial ended (or died) mid-demo."""
        rows = (
            self._db()
            .execute(
                "SELECT start_tick, stop_tick FROM demonstrations WHERE trial_id = ? ORDER BY rowid", (int(trial_id),)
            )
            .fetchall()
        )
        return [dict(start_tick=r[0], stop_tick=r[1]) for r in rows]

    def sample_counts(self, trial_id: int) -> dict[str, int]:
        rows = (
            self._db()
            .execute("SELECT source, COUNT(*) FROM samples WHERE trial_id = ? GROUP BY source", (int(trial_id),))
            .fetchall()
        )
        counts = {s: 0 for s in SOURCES}
        counts.update({r[0]: r[1] for r in rows})
        return counts

    def _where(self, trial_id: int, sources: Iterable[str], demonstrations_only: bool) -> tuple[str, list[Any]] | None:
        """The WHERE clause (and its parameters) of the trial's samples of ``sources``, optionally
        only inside its demonstration spans; None when it has no span to look in."""
        self.trial(trial_id)
        sources = tuple(sources)
        bad = [s for s in sources if s not in SOURCES]
        if bad:
            raise UserError(f"unknown sample source {bad[0]!r} (known: {', '.join(SOURCES)})")
        where = f"trial_id = ? AND source IN ({','.join('?' * len(sources))})"
        params: list[Any] = [int(trial_id), *sources]
        if demonstrations_only:
            spans = self.demonstrations(trial_id)
            if not spans:
                return None
            ors = []
            for s in spans:
                if s["stop_tick"] is None:
                    ors.append("tick >= ?")
                    params.append(s["start_tick"])
                else:
                    ors.append("(tick >= ? AND tick <= ?)")
                    params += [s["start_tick"], s["stop_tick"]]
            where += f" AND ({' OR '.join(ors)})"
        return where, params

    def demonstration_count(self, trial_id: int, *, sources: Iterable[str] = HUMAN_SOURCES) -> int:
        """How many samples of ``sources`` lie inside the trial's demonstration spans: what
        ``export_demonstrations`` writes of it."""
        found = self._where(trial_id, sources, True)
        if found is None:
            return 0
        where, params = found
        return int(self._db().execute(f"SELECT COUNT(*) FROM samples WHERE {where}", params).fetchone()[0])

    def samples(
        self,
        trial_id: int,
        *,
        sources: Iterable[str] = SOURCES,
        demonstrations_only: bool = False,
    ) -> Samples:
        """The trial's samples in (tick, drone) order, optionally only inside demonstration spans."""
        found = self._where(trial_id, sources, demonstrations_only)
        if found is None:
            return empty_samples()
        where, params = found
        rows = (
            self._db()
            .execute(
                f"SELECT tick, drone, obs, action, reward, next_obs, done, source, reward_h FROM samples WHERE {where}"
                " ORDER BY tick, drone, rowid",
                params,
            )
            .fetchall()
        )
        if not rows:
            return empty_samples()
        return Samples(
            trial=np.full(len(rows), int(trial_id), dtype=np.int64),
            tick=np.array([r[0] for r in rows], dtype=np.int64),
            drone=np.array([r[1] for r in rows], dtype=np.int64),
            obs=_stack([r[2] for r in rows], "observation"),
            action=_stack([r[3] for r in rows], "action"),
            reward=np.array([r[4] for r in rows], dtype=float),
            next_obs=_stack([r[5] for r in rows], "observation"),
            done=np.array([bool(r[6]) for r in rows]),
            source=np.array([r[7] for r in rows], dtype="<U8"),
            reward_h=np.array([r[8] for r in rows], dtype=float),
        )

    def export_demonstrations(
        self,
        out: str | Path,
        *,
        trial_ids: Sequence[int] | None = None,
        sources: Iterable[str] = HUMAN_SOURCES,
    ) -> int:
        """Write the demonstration samples of the trials (default: all) to ``out`` (.npz); returns the count."""
        ids = [t.id for t in self.trials()] if trial_ids is None else [self.trial(i).id for i in trial_ids]
        sources = tuple(sources)
        batches = [b for b in (self.samples(i, sources=sources, demonstrations_only=True) for i in ids) if len(b)]
        if batches:
            dims = {(b.obs.shape[1], b.action.shape[1]) for b in batches}
            if len(dims) > 1:
                raise UserError(f"the selected trials have different observation/action sizes {sorted(dims)}")
            merged = Samples(
                **{k: np.concatenate([getattr(b, k) for b in batches]) for k in Samples.__dataclass_fields__}
            )
        else:
            merged = empty_samples()
        save_demonstrations(out, merged)
        return len(merged)


class TrialRecorder:
    """Writes one trial. Rows added during a tick become visible (and durable) at ``end_tick``."""

    def __init__(self, con: sqlite3.Connection, trial_id: int) -> None:
        self._con = con
        self.trial_id = trial_id
        self._samples: list[tuple] = []
        self._interventions: list[tuple] = []
        self._demo_rows: list[tuple[str, tuple]] = []
        self._demo_open = False
        self.ticks = 0
        self.finished = False

    @property
    def demo_active(self) -> bool:
        return self._demo_open

    def add_samples(
        self,
        tick: int,
        drone: np.ndarray | Sequence[int] | int,
        obs: np.ndarray,
        action: np.ndarray,
        reward: np.ndarray | float,
        next_obs: np.ndarray,
        done: np.ndarray | bool,
        source: np.ndarray | Sequence[str] | str,
        reward_h: np.ndarray | float = 0.0,
    ) -> None:
        """Buffer one sample per drone: ``obs``/``next_obs`` (K, D), ``action`` (K, A), the rest (K,) or scalars.

        ``source``: tags ``operator | expert | ai``, or the integer codes of
        ``policies.supervision.Source`` (NONE and AI are recorded as ``ai``).
        ``reward_h``: the human reward advice r_H given for that drone at that tick (0 without).
        """
        drone = np.atleast_1d(np.asarray(drone, dtype=np.int64))
        k = drone.shape[0]
        obs = np.asarray(obs, dtype=float).reshape(k, -1)
        next_obs = np.asarray(next_obs, dtype=float).reshape(k, -1)
        action = np.asarray(action, dtype=float).reshape(k, -1)
        reward = np.broadcast_to(np.asarray(reward, dtype=float), (k,))
        done = np.broadcast_to(np.asarray(done, dtype=bool), (k,))
        reward_h = np.broadcast_to(np.asarray(reward_h, dtype=float), (k,))
        source = np.asarray(source)
        if source.dtype.kind in "iu":
            if source.size and (source.min() < 0 or source.max() >= _SOURCE_BY_CODE.size):
                raise ValueError(f"unknown sample source code in {np.unique(source).tolist()}")
            source = _SOURCE_BY_CODE[source]
        source = np.broadcast_to(source.astype(object), (k,))
        bad = [s for s in set(source.tolist()) if s not in SOURCES]
        if bad:
            raise ValueError(f"unknown sample source {bad[0]!r} (known: {', '.join(SOURCES)})")
        rows = zip(
            [self.trial_id] * k,
            [int(tick)] * k,
            drone.tolist(),
            _rows(obs),
            _rows(action),
            reward.tolist(),
            _rows(next_obs),
            done.astype(int).tolist(),
            [str(x) for x in source.tolist()],
            reward_h.tolist(),
        )
        self._samples.extend(rows)

    def add_intervention(
        self, tick: int, command: str, kind: str, drone: int | None = None, wall_time: float | None = None
    ) -> None:
        """Buffer one operator command as applied (``drone`` is the sysid, None for global commands)."""
        self._interventions.append(
            (
                self.trial_id,
                int(tick),
                time.time() if wall_time is None else float(wall_time),
                str(command),
                None if drone is None else int(drone),
                str(kind),
            )
        )

    def demo_start(self, tick: int) -> bool:
        """Open a demonstration span at ``tick``; False (nothing changes) if one is open already."""
        if self._demo_open:
            return False
        self._demo_open = True
        self._demo_rows.append(
            ("INSERT INTO demonstrations (trial_id, start_tick) VALUES (?, ?)", (self.trial_id, int(tick)))
        )
        return True

    def demo_stop(self, tick: int) -> bool:
        """Close the open span at ``tick`` (inclusive); False if none is open."""
        if not self._demo_open:
            return False
        self._demo_open = False
        self._demo_rows.append(
            (
                "UPDATE demonstrations SET stop_tick = ? WHERE rowid ="
                " (SELECT MAX(rowid) FROM demonstrations WHERE trial_id = ? AND stop_tick IS NULL)",
                (int(tick), self.trial_id),
            )
        )
        return True

    def end_tick(self, tick: int) -> None:
        """Commit everything buffered since the last call as one transaction; the trial now has ``tick`` ticks."""
        con = self._con
        con.execute("BEGIN")
        try:
            if self._samples:
                con.executemany("INSERT INTO samples VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)", self._samples)
            if self._interventions:
                con.executemany("INSERT INTO interventions VALUES (?, ?, ?, ?, ?, ?)", self._interventions)
            for sql, params in self._demo_rows:
                con.execute(sql, params)
            con.execute("UPDATE trials SET ticks = ? WHERE id = ?", (int(tick), self.trial_id))
            con.execute("COMMIT")
        except BaseException:
            con.execute("ROLLBACK")
            raise
        self._samples.clear()
        self._interventions.clear()
        self._demo_rows.clear()
        self.ticks = int(tick)

    def finish(self, outcome: str | None, ticks: int | None = None, **info: Any) -> None:
        """Commit the last tick, close an open demonstration and write the outcome (and extra info)."""
        if self.finished:
            return
        last = self.ticks if ticks is None else int(ticks)
        if self._demo_open:
            self.demo_stop(last)
        self.end_tick(last)
        row = self._con.execute("SELECT info FROM trials WHERE id = ?", (self.trial_id,)).fetchone()
        merged = {**json.loads(row[0] or "{}"), **info}
        self._con.execute(
            "UPDATE trials SET outcome = ?, ended_at = ?, info = ? WHERE id = ?",
            (outcome, _now(), json.dumps(merged), self.trial_id),
        )
        self._con.execute("PRAGMA wal_checkpoint(PASSIVE)")
        self.finished = True
