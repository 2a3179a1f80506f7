"""What a station's trial leaves: how it ended (``TrialResult``, ``cuas gcs --json``), its records
(``TrialRecord``: the trial store's rows, the blue link's tlog, the trajectory plot) and the
picture the GCS saw of it (``Picture``: ally telemetry and confirmed tracks, for that plot).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from gcs.app.tlog_tap import TlogTap, close_tlog
from policies.samples import Transitions
from policies.tracks import TrackArrays
from sim_vehicles.protocol.tlog import TlogWriter
from sim_vehicles.ticks import TickData


@dataclass
class TrialResult:
    """How one trial ended, and where its records went."""

    outcome: str  # success | defeat | timeout | aborted (quit) | stopped (max_ticks) | interrupted (another trial on the link)
    ticks: int
    neutralized: int
    allies_lost: int
    interventions: int
    seed: int | None
    trial_id: int | None = None
    record: str | None = None
    tlog: str | None = None
    png: str | None = None
    clock: str = "lockstep"
    wall_s: float = 0.0
    lost_links: list = field(default_factory=list)
    reassigned: int = 0
    loop_ms: list = field(default_factory=list)
    loop_cpu_ms: list = field(default_factory=list)
    scenario: str | None = None
    allies: int = 0
    interrupted_by: str | None = None  # why an ``interrupted`` trial ended

    def as_dict(self) -> dict:
        d = {
            k: getattr(self, k)
            for k in (
                "outcome",
                "ticks",
                "neutralized",
                "allies_lost",
                "interventions",
                "seed",
                "trial_id",
                "record",
                "tlog",
                "png",
                "clock",
                "wall_s",
                "lost_links",
                "reassigned",
                "scenario",
                "allies",
                "interrupted_by",
            )
        }
        if self.loop_ms:  # the loop's latency: last datagram of a tick in -> its last setpoint out
            q = np.percentile(self.loop_ms, [50, 99])
            d.update(
                loop_ms_p50=round(float(q[0]), 3),
                loop_ms_p99=round(float(q[1]), 3),
                loop_ms_max=round(float(max(self.loop_ms)), 3),
            )
        return d


class Picture:
    """Ally telemetry and confirmed tracks of every tick, for ``sim_vehicles.plot``."""

    def __init__(self) -> None:
        self.allies: list[np.ndarray] = []
        self.track_ids: list[np.ndarray] = []
        self.track_pos: list[np.ndarray] = []
        self.killed: set[int] = set()

    def record(self, tick: TickData, tracks: TrackArrays) -> None:
        a = tick.allies
        self.allies.append(np.where(a.functional[:, None], a.pos_m, np.nan))
        self.track_ids.append(tracks.ids)
        self.track_pos.append(tracks.pos_m)

    def plot(self, params, path: str | Path, title: str) -> Path | None:
        # deferred: matplotlib only when a plot is drawn
        from sim_vehicles.plot import Trajectory, plot_trajectory

        if not self.allies:
            return None
        t = len(self.allies)
        ids = np.unique(np.concatenate(self.track_ids)) if self.track_ids else np.zeros(0, dtype=np.int64)
        traj = Trajectory(params)
        pos = np.full((t, ids.size, 2), np.nan)
        alive = np.zeros((t, ids.size), dtype=bool)
        last = np.full(ids.size, -1)
        for k in range(t):
            cols = np.searchsorted(ids, self.track_ids[k])
            pos[k, cols] = self.track_pos[k]
            alive[k, cols] = True
            last[cols] = k
        alive[-1] = True
        for j in np.flatnonzero(np.isin(ids, list(self.killed))):  # a cross where assessed destroyed, not where dropped
            alive[last[j] :, j] = False
        n_max = max(a.shape[0] for a in self.allies)
        for k in range(t):
            a = self.allies[k]
            if a.shape[0] < n_max:
                a = np.vstack((a, np.full((n_max - a.shape[0], 2), np.nan)))
            traj.record_arrays(a, pos[k], alive[k])
        return plot_trajectory(traj, path, title)


class TrialRecord:
    """One trial's records in the trial store ``store`` (None: nothing is recorded): the per-drone
    samples with their source and the operator's reward advice r_H (``samples``, committed a tick at
    a time by ``end_tick``), the blue link's
    tlog through the station's ``taps`` (``tlog``), the trajectory PNG (``plot``) of the ``picture``.

    The store's recorder (``rec``) takes the interventions and demonstrations directly.
    """

    def __init__(
        self,
        store,
        taps: list[TlogTap],
        *,
        root: Path,
        tlog: bool,
        plot: bool,
        scenario: str,
        seed: int | None,
        tactic: str,
        policy: str,
        info: dict,
        say: Callable[[str], None],
    ) -> None:
        self.store, self.taps, self.root, self.plot = store, taps, root, plot
        self.say = say
        self.picture = Picture()
        self.rec = None
        self.tlog_path: Path | None = None
        if store is None:
            return
        if tlog and taps:
            stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%S.%fZ")
            self.tlog_path = root / "tlogs" / f"{stamp}-{scenario}-s{seed}-{os.getpid()}.tlog"
            w = TlogWriter(self.tlog_path)
            for t in taps:
                t.tlog = w
        self.rec = store.begin_trial(
            scenario=scenario,
            seed=seed,
            tactic=tactic,
            policy=policy,
            tlog_path=str(self.tlog_path) if self.tlog_path else None,
            info=info,
        )

    def samples(self, tick: int, tr: Transitions, reward_h: np.ndarray) -> None:
        """Tick ``tick``'s per-drone samples (``policies.samples.transitions``: the rows the learner
        gets) with the operator's reward advice ``reward_h`` (one value per row)."""
        if self.rec is not None and len(tr):
            self.rec.add_samples(
                tick,
                tr.drone,
                tr.obs,
                tr.act,
                tr.rew,
                tr.next_obs,
                tr.done,
                np.asarray(tr.source, dtype=np.int64),
                reward_h,
            )

    def end_tick(self, tick: int) -> None:
        """Commit tick ``tick``: what it recorded becomes durable as one transaction."""
        if self.rec is not None:
            self.rec.end_tick(tick)

    def abort(self, tick: TickData) -> None:
        """An exception ends the trial: keep what was recorded, mark it."""
        if self.rec is not None:
            try:
                self.rec.finish("aborted", ticks=int(tick.status.tick))
            except Exception:
                pass
        close_tlog(self.taps)

    def finish(self, res: TrialResult, params, title: str) -> TrialResult:
        """The trial's record closed with ``res`` (filled in: trial id, record, tlog, plot)."""
        close_tlog(self.taps)
        if self.rec is None:
            return res
        res.trial_id = int(self.rec.trial_id)
        res.record = str(Path(self.store.root) / "trials.sqlite") if hasattr(self.store, "root") else None
        res.tlog = str(self.tlog_path) if self.tlog_path else None
        extra = {"interrupted_by": res.interrupted_by} if res.interrupted_by is not None else {}
        self.rec.finish(
            res.outcome,
            ticks=res.ticks,
            neutralized=res.neutralized,
            allies_lost=res.allies_lost,
            interventions=res.interventions,
            lost_links=res.lost_links,
            reassigned=res.reassigned,
            clock=res.clock,
            wall_s=res.wall_s,
            **extra,
        )
        if self.plot:
            png = self.root / "plots" / f"trial-{res.trial_id}.png"
            try:
                res.png = str(self.picture.plot(params, png, title))
            except Exception as exc:  # a plot must never lose the trial's record
                self.say(f"cuas gcs: no trajectory plot ({exc})")
        return res
