"""The ground station: one object that runs the live loop, tick after tick, over a ``Link``.

Each tick ``Station``, on the one episode loop (``policies.episode.run_episode``; the station is
its hooks):

1. takes the link's ``TickData`` (ally telemetry, sensor scans, trial status; never truth) and
   runs the estimator's tracker on the scans (the crew's observer);
2. drains the operator's command sources (``--console``, piped stdin, ``--script``) and applies
   them through the supervision layer (``policies.standing_orders.StandingOrders`` -> ``Supervisor``): an
   operator command outranks the expert and the AI for that drone until released, and every one
   is recorded as an intervention;
3. takes drones whose link is lost (no heartbeat for 3 s) out of the assignment; an operator's
   designation on a lost drone goes to the nearest free drone; the tactics reassign the rest;
4. asks the ``DecisionStack`` (supervision > tactics > drone layer) for this tick's setpoints and
   effector commands, adds the operator's one-shot ``fire`` orders, and hands them to the link;
5. records the tick in the trial store (samples with their source, reward advice r_H,
   interventions, demonstrations; ``gcs.app.results.TrialRecord``), mirrors the confirmed tracks
   as ADSB_VEHICLE messages (``gcs.app.mirror``), updates the viewer (it throttles itself to the
   screen rate) and the one-line live status (``gcs.app.status_line``).

The decision stack and the tracker are the caller's (``gcs.app.crew.Crew``, built by
``gcs.cli.gcs.make_station``).

Clock: the link decides (``Link.realtime``). Over MAVLink the station asks the swarm for a reset
and the link reads from the reply whether the swarm runs lockstep (the station steps it as fast as
it can) or in real time (the station answers each tick the swarm produces). ``pause`` stops a
lockstep clock; a real-time swarm cannot be stopped, so there ``pause`` makes every drone hold
still until ``resume``. In real time the station sends the setpoints (``Link.send``), then does its
bookkeeping, then waits (``Link.wait_tick``); a silent swarm never ends the session: the links are
watched meanwhile.

Fleet and scenario: the link's. What the swarm announced (``Link.swarm``) replaces the station's
scenario at every trial, so the parameters, the drones and the records are the swarm's. When the
link carries another trial than the one in play (``TrialChanged``: the swarm was restarted, or
someone else reset it), the trial in play ends as ``interrupted``, recorded, and the next one takes
over the new trial (real time) or resets it (lockstep), with a fresh picture: tracker, decision
stack, operator orders, script, ``--max-ticks``.

The blue link's tlog and the loop's latency (``gcs.app.tlog_tap``): the station taps its own link
sockets (``Link.tap``); the tap writes every packet of a recorded trial to its tlog and times the
arrival of a tick's last datagram and the sending of its last setpoint (``cuas bench gcs``).
"""

from __future__ import annotations

import gc
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

import numpy as np

from gcs import console as C
from gcs.app import status_line as V
from gcs.app.crew import Crew
from gcs.app.mirror import AdsbMirror
from gcs.app.results import Picture, TrialRecord, TrialResult
from gcs.app.status_line import StatusLine
from gcs.app.tlog_tap import TlogTap, close_tlog, tap_link
from gcs.store import TrialStore
from policies import orders as O
from policies.episode import EpisodeHooks, run_episode
from policies.samples import transitions
from policies.script_source import ScriptSource
from policies.stack import Decision, DecisionStack
from policies.standing_orders import NO_TRACK, StandingOrders
from policies.supervision import Source
from policies.tracks import TrackArrays
from sim_vehicles.errors import LinkError, TrialChanged, UserError
from sim_vehicles.ticks import Link, TickData
from sim_vehicles.world import AllyActions

__all__ = [
    "AdsbMirror",
    "Crew",
    "Picture",
    "Station",
    "StationConfig",
    "StatusLine",
    "TlogTap",
    "TrialResult",
    "tap_link",
]

WAIT_SLICE_S = 0.5  # real time: how long to wait for a tick before looking at the links again


class _Quit(Exception):
    """The operator quit while the station waited for a tick."""


@dataclass(frozen=True, kw_only=True)
class StationConfig:
    """How the ground station runs (the ``cuas gcs`` / ``cuas run`` flags; the tactic and the drone
    layer are the crew's)."""

    record: str | None = "runs"
    """Trial store directory (samples, interventions, demonstrations, tlogs); None: record nothing."""
    tlog: bool = True
    """Write the blue link's tlog of every recorded trial under ``RECORD/tlogs/``."""
    plot: bool = True
    """Write the trajectory PNG (what the GCS saw) of every trial under ``RECORD/plots/``."""
    mirror: tuple[tuple[str, int], ...] = ()
    """Clients that get the fused tracks as ADSB_VEHICLE."""
    status: bool = True
    """Print the one-line live status on stderr."""
    status_every_s: float | None = None
    """How often; None: 4 Hz rewritten in place on a terminal, every 5 s as lines otherwise.
    With an interactive console on the same terminal the status is never rewritten in place
    (it would clobber the line being typed): a line every ``status_every_s``."""
    console_tty: bool = False
    """The operator types on this terminal (``--console`` on a TTY)."""
    max_ticks: int | None = None
    """Stop a trial after this many ticks (outcome ``stopped``); None: to the end."""
    reward: str = "shaped"
    """The samples' reward (``policies.samples``): shaped (the learner's default) or paper (the world's r^i)."""
    kill_bonus: float = 2.0
    """The shaped reward of a kill."""
    gamma: float = 0.95
    """The discount of the shaped reward's potential term (gamma Phi' - Phi), the learner's default."""


class Station(EpisodeHooks):
    """Link -> tracker -> supervision/tactics/drone layer -> setpoints and effector commands.

    ``crew``: the decision stack and the observer (tracker), built by the caller for the link's
    scenario (``Crew``). The station is the episode loop's hooks (``policies.episode``).
    """

    def __init__(
        self,
        link: Link,
        crew: Crew,
        config: StationConfig = StationConfig(),
        *,
        sources: C.Sources | None = None,
        viewer=None,
        out: TextIO | None = None,
        status_out: TextIO | None = None,
        store=None,
        learning=None,
        tactics=None,
    ) -> None:
        self.link = link
        self.learning = learning  # gcs.app.learning.LiveLearning: the learner beside the loop (--learn)
        self.tactics = tactics  # gcs.app.learning.LiveTactics: the tactics layer's (--learn --layer tactics)
        self.crew = crew
        self.scenario = crew.scenario
        self.params = crew.scenario.params
        self.config = config
        self.sources = sources if sources is not None else C.Sources([])
        self.viewer = viewer
        self.out = sys.stdout if out is None else out
        self.line = StatusLine(
            status_out,
            enabled=config.status,
            every_s=config.status_every_s,
            inplace=False if config.console_tty else None,
        )
        self.mirror = AdsbMirror(config.mirror) if config.mirror else None
        self.taps = tap_link(link)
        self.store = store
        if self.store is None and config.record is not None:
            self.store = TrialStore(config.record)
        self.quit = False
        self.paused = False
        self.realtime = link.realtime
        self.take_over = False  # the next trial takes over the link's newer trial (real time) instead of a reset
        self.change: str | None = None  # why the last trial was interrupted
        self.trial: TrialRecord | None = None
        self.loop_ms: list[float] = []  # per tick: last datagram in -> last setpoint out (MAVLink only)
        self.loop_cpu_ms: list[float] = []  # the same span in this thread's CPU time

    @property
    def stack(self) -> DecisionStack:
        return self.crew.stack

    @property
    def rec(self):
        """The trial store's recorder of the trial in play (None: nothing recorded)."""
        return self.trial.rec if self.trial is not None else None

    # -- one trial ------------------------------------------------------------------------

    def run_trial(self, seed: int | None) -> TrialResult | None:
        """Play one trial to its end (or to ``quit``) and return how it ended. After a trial that
        ended ``interrupted`` in real time, this one takes over the link's new trial (its seed is
        the swarm's) instead of resetting; None if the operator quit while waiting for it."""
        wall0 = time.monotonic()
        gc.collect()  # before the trial's first tick is asked for: a full collection is ~0.2 s with torch loaded
        if self.take_over:
            self.take_over = False
            try:
                tick = self._adopt()
            except _Quit:
                return None
            info = self.link.swarm
            seed = info.seed if info is not None else None
        else:
            tick = self.link.reset(seed)
        self.change = None
        self.realtime = self.link.realtime
        self._follow_scenario()
        self.seed = seed
        self.trial = None
        self._tick = tick
        self._gc_was: bool | None = None
        self.team_return = 0.0
        if self.learning is not None:
            self.learning.begin_trial(self.params)
        if self.tactics is not None:
            self.tactics.begin_trial(self.stack)
        try:
            run_episode(self.link, self.crew.stack, self.crew.observer, seed, hooks=self, first=tick)
        except BaseException:
            if self.trial is not None:
                self.trial.abort(self._tick)
            else:
                close_tlog(self.taps)
            raise
        finally:
            if self._gc_was is not None:
                if self._gc_was:
                    gc.enable()
                gc.unfreeze()
        res = self._finish(self._tick, seed, time.monotonic() - wall0)
        if self.tactics is not None:
            self.tactics.trial_done(res)
        if self.learning is not None:
            swap = self.learning.trial_done(res, self.team_return)
            if swap is not None:  # hot swap: the newest checkpoint flies the next trial
                self.crew.set_policy(swap, self.learning.flying_path)
                self.line.say(f"cuas gcs: the drone layer is now {self.learning.flying_path}")
        return res

    # -- the episode loop's hooks -------------------------------------------------------------

    def begin(self, tick: TickData) -> None:
        """The trial's first tick: a fresh picture, orders and record."""
        self._begin(tick, self.seed)
        if self.tactics is not None:
            self.tactics.hooks.begin(tick)
        # the cyclic garbage collector runs between ticks (after_tick), never inside one; what the
        # full collection before the reset left is frozen out of its way
        gc.freeze()
        self._gc_was = gc.isenabled()
        gc.disable()

    def stop(self, tick: TickData) -> bool:
        return self.quit or (self.config.max_ticks is not None and tick.status.tick > self.config.max_ticks)

    def before_act(self, tick: TickData, tracks: TrackArrays) -> None:
        """The tracks (the tracker ran on this tick's scans), the operator's commands, lost links,
        and the standing orders into the supervision layer."""
        p = self.params
        self.full_tracks = self.crew.observer.last
        self.tracks = tracks
        self._commands(tick)
        self._lost_links(tick)
        live = self.stack.live_tracks(tracks)
        self.orders.to_supervisor(
            self.stack.supervisor,
            live.ids,
            live.pos_m,
            tick.allies.pos_m,
            v_max_m_s=p.v_sr_max_m_s,
            dt_s=p.dt_s,
            center_m=p.p_ra_m,
            last_target_id=self.decision.target_id if self.decision is not None else None,
        )

    def explore(self, tick: TickData):
        """Step 1 of the learner (``--learn``): the drones that explore, the expert's among them."""
        if self.learning is None:
            return None, None
        return self.learning.explore(self.n)

    def after_act(self, tick: TickData, tracks: TrackArrays, actions: AllyActions, decision: Decision) -> AllyActions:
        """The operator's one-shot fire orders and pause on this tick's commands; ``after_tick``
        does the rest."""
        a = tick.allies
        if self.fire.any():
            ok = a.functional & a.link_up
            for j, name in enumerate(O.EFFECTORS):
                getattr(actions, name)[:] |= self.fire[:, j] & ok
            decision.fired |= self.fire.any(axis=1) & ok
            self.fire[:] = False
        if self.paused:  # real time: the swarm's clock cannot be stopped, so the drones hold still
            actions.speed_ratio[:] = 0.0
        self.decision = decision
        self._pending = (tick, decision)
        return actions

    def advance(self, link: Link, actions: AllyActions) -> TickData | None:
        """Paused in lockstep: hold; then the commands to the link and the next tick (None: the
        operator quit, or the link carries another trial)."""
        tick = self._tick
        while self.paused and not self.quit and not self.realtime:
            self.after_tick()
            self._idle(tick)
        if self.quit:
            return None
        self._last_tick = tick
        try:
            return self._step(actions)
        except _Quit:
            return None
        except TrialChanged as exc:
            self.change = str(exc)
            self.take_over = self.realtime
            return None

    def after_step(self, tick: TickData) -> None:
        self._tick = tick
        self.team_return += tick.status.team_reward
        if self.learning is not None:
            self.learning.run.count_tick()
        if self.tactics is not None:
            self.tactics.hooks.after_step(tick)

    def end(self, tick: TickData) -> None:
        """The final tick (no commands): close the last samples, draw the last frame."""
        self._tick = tick
        self.after_tick()
        if self.tactics is not None:
            self.tactics.hooks.end(tick)
        self.tracks = self.crew.observer(tick)
        self.full_tracks = self.crew.observer.last
        killed_ids = self.stack._assess(tick.status.neutralized)  # the kills of the last tick, as the learner's
        self._close_samples(tick, self.stack.live_tracks(self.tracks), killed_ids)
        self._prev = None
        self.trial.picture.killed.update(int(x) for x in self.stack.dead_ids)
        self.trial.end_tick(int(tick.status.tick))
        self.trial.picture.record(tick, self.stack.live_tracks(self.tracks))
        if self.mirror is not None:
            self.mirror.update(self.tracks, force=True)
        if self.viewer is not None:
            self._view(tick, self.decision)
            self.viewer.flush()

    def after_tick(self) -> None:
        """What the tick's setpoints do not wait for: records, picture, mirror, viewer, status.

        In real time it runs once the setpoints are sent, while the swarm computes the next tick.
        """
        if self._pending is None:
            return
        tick, dec = self._pending
        self._pending = None
        self._close_samples(tick, self.tracks, dec.killed_ids)
        if self.learning is not None:
            advised = (dec.motion_source == Source.OPERATOR).any() or self.reward_h.any() or self.orders.judged.any()
            self.learning.tick(bool(advised))
        if self.tactics is not None and self.reward_h.any():  # reward D +1|-1: on the layer's pending decision
            self.tactics.hooks.advise_reward(np.sign(self.reward_h))
        self._prev = (tick, dec, self.reward_h.copy(), self.orders.judged.copy())
        self.reward_h[:] = 0.0
        self.trial.picture.killed.update(int(x) for x in self.stack.dead_ids)
        self.trial.end_tick(int(tick.status.tick))
        self.trial.picture.record(tick, self.stack.live_tracks(self.tracks))
        if self.mirror is not None:
            self.mirror.update(self.tracks)
        self._view(tick, dec)
        self._status(int(tick.status.tick), tick)
        k = int(tick.status.tick)
        gc.collect(2 if k % 200 == 0 else 0)

    def _close_samples(self, tick: TickData, tracks: TrackArrays, killed_ids: np.ndarray) -> None:
        """The samples of the tick before, closed with ``tick``'s data (``policies.samples``: the
        rows ``cuas train`` learns from), into the trial store and to the learner, with the
        operator's reward advice: ``reward D +1|-1`` given on that tick, or the judgement of a
        ``reward D approach`` (+1 where D closed on its target or destroyed it, -1 where it opened)."""
        if self._prev is None or (self.trial.rec is None and self.learning is None):
            return
        t0, d0, rh0, judged0 = self._prev
        reward, kill_bonus, gamma = self._sample_knobs()
        p = self.params
        tr = transitions(
            d0,
            t0.status.neutralized,
            tick,
            tracks,
            killed_ids,
            obs_velocity=self.crew.obs_velocity,
            reward=reward,
            kill_bonus=kill_bonus,
            v_step_m=p.v_sr_max_m_s * p.dt_s,
            gamma=gamma,
        )
        rh = rh0[tr.drone]
        judge = judged0[tr.drone] & (rh == 0)
        if judge.any():
            d1 = np.hypot(tr.rel_m[:, 0], tr.rel_m[:, 1])
            d2 = np.hypot(tr.next_rel_m[:, 0], tr.next_rel_m[:, 1])
            verdict = np.where(tr.killed | (d2 < d1), 1.0, np.where(d2 > d1, -1.0, 0.0))
            rh[judge] = verdict[judge]
        self.trial.samples(int(t0.status.tick), tr, rh)
        if self.learning is not None:
            self.learning.learn(tr, rh)

    def _sample_knobs(self) -> tuple[str, float, float]:
        """The samples' reward, kill bonus and discount: the learner's when it learns, else the station's."""
        cfg = self.learning.cfg if self.learning is not None else self.config
        return cfg.reward, cfg.kill_bonus, cfg.gamma

    # -- the link -------------------------------------------------------------------------

    def _step(self, actions: AllyActions) -> TickData:
        """Send the tick's commands and get the next tick; the loop latency is measured here."""
        taps = self.taps
        t_in = cpu_in = None
        if taps:
            last = max(taps, key=lambda t: t.last_recv_s)
            t_in, cpu_in = last.last_recv_s, last.last_recv_cpu_s
        link = self.link
        if self.realtime:  # the bookkeeping runs between sending the setpoints and the next tick
            after = link.send(actions)
            sent = self._last_setpoint()
            self.after_tick()
            tick = self._wait_realtime(after)
        else:
            self.after_tick()
            tick = link.step(actions)
            sent = self._last_setpoint()
        if t_in is not None and sent is not None and sent[0] >= t_in:
            self.loop_ms.append((sent[0] - t_in) * 1000.0)
            self.loop_cpu_ms.append((sent[1] - cpu_in) * 1000.0)
        return tick

    def _wait_realtime(self, after: int) -> TickData:
        """The next tick of a real-time swarm, however long it takes.

        While no tick comes, the station watches the links (allies whose heartbeats stop are
        marked lost after 3 s), answers the console, and waits on; the status line says the swarm
        is silent once no tick came for three tick periods (and at least 2 s). A newer trial on
        the link ends the wait (``TrialChanged``, from the link).
        """
        link = self.link
        last = self._last_tick
        t0 = time.monotonic()
        info = link.swarm
        period_s = self.params.dt_s / info.speedup if info is not None and info.realtime else self.params.dt_s
        while True:
            try:
                return link.wait_tick(after, WAIT_SLICE_S)
            except TrialChanged:
                raise
            except LinkError:
                pass
            if last is not None:
                if self.n:
                    up, since = link.heartbeat_states(self.n)
                    self._links(int(last.status.tick), up, last.allies.functional, last.allies.pos_m, since)
                self._commands(last)
                if self.quit:
                    raise _Quit()
                silent_s = time.monotonic() - t0
                if silent_s >= max(3 * period_s, 2.0):
                    st = link.status or last.status
                    self.line.show(
                        f"tick {st.tick} | no tick from the swarm for {silent_s:.0f} s | "
                        f"allies up {int(self.link_was_up.sum())}/{self.n}"
                    )

    def _last_setpoint(self) -> tuple[float, float] | None:
        if not self.taps:
            return None
        t = max(self.taps, key=lambda t: t.last_setpoint_s)
        return t.last_setpoint_s, t.last_setpoint_cpu_s

    def _adopt(self) -> TickData:
        """Real time: the link's newer trial, from its first complete tick (console answered meanwhile)."""
        while True:
            try:
                return self.link.adopt(timeout_s=WAIT_SLICE_S)
            except TrialChanged:
                continue  # yet another trial came meanwhile: take that one
            except LinkError:
                if self._last_tick is not None:
                    self._commands(self._last_tick)
                if self.quit:
                    raise _Quit() from None

    def _idle(self, tick: TickData) -> None:
        """Paused in lockstep: keep the link alive and the console answered."""
        self.link.pump(0.05)
        self._commands(tick)
        self._status(int(tick.status.tick), tick)

    def _follow_scenario(self) -> None:
        """Fly the scenario the swarm announced for this trial (its parameters: ranges, restricted
        area, radars); the crew's decision stack and tracker follow when it is not the station's."""
        info = self.link.swarm
        if info is None or info.scenario == self.scenario:
            return
        if self.scenario is not None:
            self.line.say(f"cuas gcs: the swarm runs {info.scenario.name} now (was {self.scenario.name}); following it")
        self.scenario = info.scenario
        self.params = info.scenario.params
        self.crew.follow(info.scenario)
        if self.viewer is not None and hasattr(self.viewer, "set_params"):
            self.viewer.set_params(self.params)

    def _begin(self, tick: TickData, seed: int | None) -> None:
        n = len(tick.allies)
        self.n = n
        for src in getattr(self.sources, "sources", []):  # a script plays again from its first line each trial
            if isinstance(src, ScriptSource):
                rewind = getattr(src, "rewind", None)
                if rewind is not None:
                    rewind()
                else:
                    src._next = 0
        self.sources.set_drones(n)
        self.orders = StandingOrders(n)
        self.fire = np.zeros((n, 4), dtype=bool)  # one-shot operator fire orders (emp, jam, spoof, hack)
        self.reward_h = np.zeros(n)
        self.link_was_up = np.asarray(tick.allies.link_up, dtype=bool).copy()  # not heard yet is not "lost"
        self.lost_links: list[dict] = []
        self.reassigned = 0
        self.interventions = 0
        self.quit = False
        self.paused = False
        self.loop_ms = []
        self.loop_cpu_ms = []
        self.tracks = TrackArrays.empty()
        self.full_tracks = None
        self.decision: Decision | None = None
        self._pending: tuple[TickData, Decision] | None = None
        self._prev: tuple[TickData, Decision, np.ndarray, np.ndarray] | None = None  # the tick whose samples are open
        self._last_tick: TickData | None = tick
        info = self.link.swarm
        reward, kill_bonus, gamma = self._sample_knobs()
        ids = (
            {}
            if info is None
            else {"swarm_session": info.session, "swarm_trial": info.trial, "sensors": info.n_sensors}
        )
        self.trial = TrialRecord(
            self.store,
            self.taps,
            root=self._root(),
            tlog=self.config.tlog,
            plot=self.config.plot,
            scenario=self.scenario.name,
            seed=seed,
            tactic=self.crew.tactic,
            policy=self.crew.policy,
            info={
                "clock": "realtime" if self.realtime else "lockstep",
                "allies": n,
                "reward": reward,
                "kill_bonus": kill_bonus,
                "gamma": gamma,
                **ids,
                **(
                    {"learning": str(self.learning.out_dir), "flying": str(self.learning.flying_path)}
                    if self.learning is not None
                    else {}
                ),
                **({"learning_tactics": str(self.tactics.out_dir)} if self.tactics is not None else {}),
            },
            say=self.line.say,
        )

    def _root(self) -> Path:
        return Path(self.store.root) if hasattr(self.store, "root") else Path(self.config.record or "runs")

    def _finish(self, tick: TickData, seed: int | None, wall_s: float) -> TrialResult:
        st = tick.status
        self._status(int(st.tick), tick, force=True)  # the status line always ends on the trial's last tick
        self.line.end()
        ticks = int(st.tick - 1)  # the ticks the world advanced (reset delivers tick 1), as in policies.episode
        if self.change is not None:
            outcome = "interrupted"
        else:
            outcome = str(st.outcome) if st.outcome is not None else ("aborted" if self.quit else "stopped")
        res = TrialResult(
            outcome=outcome,
            ticks=ticks,
            neutralized=int(st.neutralized),
            allies_lost=int(st.allies_lost),
            interventions=self.interventions,
            seed=seed,
            clock="realtime" if self.realtime else "lockstep",
            wall_s=round(wall_s, 3),
            lost_links=list(self.lost_links),
            reassigned=self.reassigned,
            loop_ms=list(self.loop_ms),
            loop_cpu_ms=list(self.loop_cpu_ms),
            scenario=self.scenario.name,
            allies=self.n,
            interrupted_by=self.change,
        )
        title = (
            f"{self.scenario.name}, seed {seed}, {self.crew.tactic}/{self.crew.policy}"
            f"{', operator' if res.interventions else ''}: {outcome} after {ticks} ticks\n"
            "allies from telemetry, enemies as the GCS tracked them"
        )
        return self.trial.finish(res, self.params, title)

    # -- operator commands ----------------------------------------------------------------------

    def _commands(self, tick: TickData) -> None:
        k = int(tick.status.tick)
        try:
            cmds = self.sources.poll(k, tick.t_s)
        except Exception as exc:  # a source must never take the loop down
            self.line.say(f"cuas gcs: command source failed ({exc})")
            return
        for cmd in cmds:
            try:
                self._apply(cmd, tick)
            except (O.CommandError, UserError, ValueError, IndexError) as exc:
                self.line.say(f"? {exc}")

    def _apply(self, cmd: O.Command, tick: TickData) -> None:
        k = int(tick.status.tick)
        if cmd.all_drones:  # ``all``: the command for every drone that can take it, one intervention
            up = tick.allies.functional & tick.allies.link_up
            for d in np.flatnonzero(up).tolist():
                self._order(cmd.for_drone(d + 1), tick)
        elif not self._order(cmd, tick):
            return  # a question (status, tracks, help), not an intervention
        self.interventions += 1
        if self.rec is not None:
            self.rec.add_intervention(
                k, cmd.text or cmd.kind, cmd.kind, drone=cmd.drone if not cmd.all_drones else None
            )

    def _order(self, cmd: O.Command, tick: TickData) -> bool:
        """Carry out one command (for one drone, or a global one); False for a question."""
        k = int(tick.status.tick)
        a = tick.allies
        i = cmd.index
        if i is not None and not 0 <= i < self.n:
            raise O.CommandError(f"no drone {cmd.drone} (drones are 1..{self.n}); {O.USAGE[cmd.kind]}")
        if i is not None and not isinstance(cmd, O.Release) and not (a.functional[i] and a.link_up[i]):
            why = "is destroyed" if not a.functional[i] else "has lost its link"
            raise O.CommandError(f"D{cmd.drone} {why}: {cmd.text or cmd.kind} not applied")
        if isinstance(cmd, O.Status):
            self._say(self._status_text(tick))
            return False
        if isinstance(cmd, O.Tracks):
            t = self.tracks
            self._say(
                C.format_tracks(t.ids, t.pos_m, vel_m_s=t.vel_m_s, payload=t.payload, center_m=self.params.p_ra_m)
            )
            return False
        if isinstance(cmd, O.Help):
            self._say(O.help_text(cmd.topic))
            return False
        if self.orders.apply(cmd, a.pos_m):
            pass
        elif isinstance(cmd, O.Fire):
            self.fire[i, O.EFFECTORS.index(cmd.effector)] = True
        elif isinstance(cmd, O.Reward):
            self.reward_h[i] = float(cmd.value)  # (``reward D approach`` is a standing order)
        elif isinstance(cmd, O.Pause):
            self.paused = True
            self.line.say("paused" + (" (real time: the drones hold still until resume)" if self.realtime else ""))
        elif isinstance(cmd, O.Resume):
            self.paused = False
            self.line.say("resumed")
        elif isinstance(cmd, O.Demo):
            if self.rec is not None:
                ok = self.rec.demo_start(k) if cmd.action == "start" else self.rec.demo_stop(k)
                if not ok:
                    self._say(
                        f"demo {cmd.action}: " + ("already recording" if cmd.action == "start" else "not recording")
                    )
            else:
                self._say("demo: nothing is recorded (--no-record)")
        elif isinstance(cmd, O.Quit):
            self.quit = True
        return True

    def _say(self, text: str) -> None:
        """A console reply (status, tracks, help) on the console's output."""
        if self.out is self.line.out:
            self.line.say(text)
            return
        try:
            self.out.write(text + "\n")
            self.out.flush()
        except (OSError, ValueError):
            pass

    # -- lost links -----------------------------------------------------------------------------

    def _lost_links(self, tick: TickData) -> None:
        a = tick.allies
        self._links(int(tick.status.tick), a.link_up, a.functional, a.pos_m, a.since_heartbeat_s)

    def _links(
        self, k: int, link_up: np.ndarray, functional: np.ndarray, pos_m: np.ndarray, since_s: np.ndarray
    ) -> None:
        """Lost and found links: events, messages, and the operator's orders of a lost drone moved."""
        link_up = np.asarray(link_up, dtype=bool)
        if link_up.shape != self.link_was_up.shape:  # not this trial's fleet (never from one link's trial)
            return
        up = link_up & functional
        newly = np.flatnonzero(self.link_was_up & ~up & functional)
        back = np.flatnonzero(~self.link_was_up & up)
        self.link_was_up = link_up.copy()
        a_pos = np.asarray(pos_m, dtype=float)
        o = self.orders
        for i in newly.tolist():
            note = {"tick": k, "drone": i + 1, "event": "lost"}
            msg = f"D{i + 1}: link lost (no heartbeat for {since_s[i]:.1f} s), out of the assignment"
            if o.designation[i] is not None:
                free = up & ~o.designated & ~o.flown
                free[i] = False
                if free.any():
                    d = np.where(free, np.hypot(*(a_pos - a_pos[i]).T), np.inf)
                    j = int(np.argmin(d))
                    o.designation[j], o.locked[j] = o.designation[i], o.locked[i]
                    o.mode[j] = 0
                    note["to"] = j + 1
                    msg += f"; its target ({o.designation[i]}) goes to D{j + 1}"
                    self.reassigned += 1
                o.designation[i] = None
                o.locked[i] = NO_TRACK
            self.lost_links.append(note)
            self.line.say(msg)
        for i in back.tolist():
            self.lost_links.append({"tick": k, "drone": i + 1, "event": "back"})
            self.line.say(f"D{i + 1}: link back")

    # -- viewer and status ------------------------------------------------------------------------

    def _view(self, tick: TickData, dec: Decision | None) -> None:
        if self.viewer is None:
            return
        try:
            hud = V.hud_text(tick, self.paused, self.orders.in_force())
            self.viewer.update(V.viewer_scene(tick, self.full_tracks, dec, V.controllers(self.decision, self.n), hud))
        except Exception as exc:  # the viewer is a window on the loop, never its master
            self.line.say(f"viewer: {exc}; viewer off")
            self.viewer = None

    def _demo(self) -> bool:
        return bool(self.rec is not None and self.rec.demo_active)

    def _status_text(self, tick: TickData) -> str:
        a = tick.allies
        d = self.decision
        return C.format_status(
            int(tick.status.tick),
            tick.t_s,
            a.pos_m,
            a.functional,
            controller=V.controllers(d, self.n),
            target=d.target_id if d is not None else None,
            link_up=a.link_up,
            paused=self.paused,
            demo=self._demo(),
            outcome=tick.status.outcome,
        )

    def _status(self, k: int, tick: TickData, force: bool = False) -> None:
        if self.line.enabled:
            text = V.status_text(k, tick, self.decision, len(self.tracks), self.loop_ms, self.paused, self._demo())
            if self.learning is not None:
                text += " | " + self.learning.status()
            if self.tactics is not None:
                text += " | " + self.tactics.status()
            self.line.show(text, force=force)

    def close(self) -> None:
        close_tlog(self.taps)
        if self.learning is not None:
            self.learning.close()
        if self.tactics is not None:
            self.tactics.close()
        if self.mirror is not None:
            self.mirror.close()
        if self.viewer is not None:
            try:
                self.viewer.close()
            except Exception:
                pass
        try:
            self.sources.close()
        except Exception:
            pass
