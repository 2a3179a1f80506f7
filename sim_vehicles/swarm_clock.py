"""The swarm's simulation clock: lockstep steps, resets, the tick's batch and its trial status, the announcement.

Clock. In lockstep the world advances one tick per CUAS_CLOCK step request whose commands have
all arrived (else the reply says INCOMPLETE and the GCS resends); a repeated request id gets the
same batch again, so a lost datagram costs a retry, never a divergence. In real time the world
ticks every ``dt / speedup`` of wall time with whatever setpoints the vehicles hold. Each tick's
batch is: per ground radar CUAS_SENSOR_STATE + CUAS_DETECTIONS, per ally LOCAL_POSITION_NED +
ATTITUDE + CUAS_ALLY_STATE + CUAS_DETECTIONS, then the clock's CUAS_TRIAL_STATUS (which counts
the batch's messages).

Announcement. The clock tells what it runs, so that a ground station learns its fleet from the
link: CUAS_SCENARIO (the scenario as JSON in parts, the trial's seed, its allies and sensors,
the clock's speed) goes out before the first batch of every trial and once a second. Every
CUAS_TRIAL_STATUS names the swarm (``session``, drawn at start) and the trial (``trial``, one
more at every reset), so that a station tells another trial or another swarm from this one.

``SwarmClock`` is a part of ``sim_vehicles.swarm.Swarm`` (its state is the swarm's).
"""

from __future__ import annotations

import secrets
import time
from typing import NamedTuple

import numpy as np

from sim_vehicles.protocol import codec
from sim_vehicles.scenario import load_scenario, scenario_text
from sim_vehicles.swarm_endpoints import MAX_DATAGRAM
from sim_vehicles.vehicles import wire_args
from sim_vehicles.world import World

STATE_OK, STATE_INCOMPLETE, STATE_STALE, STATE_ERROR, STATE_REALTIME = 0, 1, 2, 3, 4
OP_STEP, OP_RESET, OP_QUERY = 0, 1, 2


class Clock(NamedTuple):
    """CUAS_CLOCK, the GCS's request to the simulation clock."""

    seed: int
    request_id: int
    tick: int
    n_commands: int
    target_system: int
    target_component: int
    op: int
    has_seed: int
    scenario: bytes


_CLOCK_IX: tuple | None = None


def clock_request(fr: codec.Framer, t: tuple) -> Clock:
    """A CUAS_CLOCK wire tuple as a ``Clock``."""
    global _CLOCK_IX
    if _CLOCK_IX is None:
        _CLOCK_IX = tuple(fr.spec(54005).index(n) for n in Clock._fields)
    return Clock(*[t[k] for k in _CLOCK_IX])


class SwarmClock:
    """The clock's side of the swarm: requests answered, trials reset, ticks stepped and sent."""

    def _handle_clock(self, m: Clock, addr) -> None:
        self.requester = addr
        rid = m.request_id
        if self.last_batch is not None and rid == self.last_batch[0] and rid != 0:
            self._resend()
            return
        if rid != 0 and rid == self.last_request and m.op == OP_RESET and self.last_batch is not None:
            # real time: a repeated reset (its reply lost, or the GCS slow) after the clock ticked on:
            # the trial it started as it is now, never a second reset
            self._resend(rid)
            return
        if rid < self.last_request:
            self.counters.bump("stale clock request", f"request {rid} after {self.last_request}")
            self._status(rid, STATE_STALE, 0, addr)
            return
        if m.op == OP_RESET:
            self._reset(m, addr)
        elif m.op == OP_STEP:
            if not self.cfg.lockstep:
                self._status(rid, STATE_REALTIME, 0, addr)
                return
            self._step(m, addr)
        else:
            self._status(rid, STATE_REALTIME if not self.cfg.lockstep else STATE_OK, 0, addr)

    def _reset(self, m, addr) -> None:
        name = m.scenario.decode("utf-8", "replace") if isinstance(m.scenario, bytes) else m.scenario
        name = name.rstrip("\x00")
        if name and name != self.scenario.name and name != self.cfg.scenario:
            try:
                self.scenario = load_scenario(name)
            except Exception as exc:  # a UserError from the scenario loader: answer, never crash
                self.counters.bump("bad scenario in reset", str(exc))
                self._status(m.request_id, STATE_ERROR, 0, addr)
                return
        self.last_request = m.request_id
        self.world = World(self.scenario, seed=int(m.seed) if m.has_seed else trial_seed(None))
        self._new_trial()
        self._announce()
        self._send_batch(0.0, np.zeros(self.world.n_allies), m.request_id)

    def _step(self, m, addr) -> None:
        w = self.world
        k = w.tick
        if m.tick != k:
            self._status(m.request_id, STATE_STALE, 0, addr)
            return
        have = lambda: np.count_nonzero(self.fleet.commanded(k, self.dt_s)) + np.count_nonzero(self.gr_cmd_tick == k)  # noqa: E731
        if have() < m.n_commands:
            self._drain_vehicles()
            if have() < m.n_commands:
                self._status(m.request_id, STATE_INCOMPLETE, 0, addr)
                return
        self.last_request = m.request_id
        self._tick(m.request_id)

    # -- the tick -------------------------------------------------------------------------

    def _tick(self, request_id: int) -> None:
        w = self.world
        self.fleet.failsafe(time.monotonic())
        acts = self.fleet.actions(self.gr_rate)
        res = w.step(acts, self._enemy_next)
        self.ticks += 1
        self._send_batch(res.reward, res.ally_rewards, request_id)

    def _send_batch(self, reward: float, ally_rewards: np.ndarray, request_id: int) -> None:
        """The tick's batch, every endpoint's packets framed in one call (``codec.frame_batch``):
        per ground radar CUAS_SENSOR_STATE and its CUAS_DETECTIONS, per ally LOCAL_POSITION_NED,
        ATTITUDE, CUAS_ALLY_STATE and its CUAS_DETECTIONS; then the clock's CUAS_TRIAL_STATUS."""
        w = self.world
        tick, n_gr, n = w.tick, w.n_gr, w.n_allies
        payload, endpoint, msgid, pstart, psize = codec.batch_payload(
            self.clock.fr,
            wire_args(w),
            tick,
            self.dt_s,
            w.gr_heading_rad,
            w.detections.sensor_active[:n_gr],
            ally_rewards,
        )
        plan = (self.sensors[:n_gr] + self.allies[:n], endpoint, msgid, payload, pstart, psize)
        status = (
            54006,
            (
                request_id,
                tick,
                float(reward),
                self.dt_s,
                n,
                n_gr,
                w.n_enemies - np.count_nonzero(w.enemies.functional),
                n - np.count_nonzero(w.allies.functional),
                int(endpoint.shape[0]),
                codec.OUTCOME_CODES[w.outcome],
                STATE_OK if self.cfg.lockstep else STATE_REALTIME,
                self.session,
                self.trial,
            ),
        )
        self.last_batch = (request_id, plan, status)
        self._send_plan(plan)
        self._send_status(status)
        # the enemies' command for the next tick depends on this state alone (the attacker sees
        # the world, not our GCS): it crosses the red link now, while the GCS reads the batch
        self._enemy_next = self.red.command(w)
        if self.detlog is not None:
            self.detlog.write_tick(w)

    def _send_plan(self, plan: tuple) -> None:
        eps, endpoint, msgid, payload, pstart, psize = plan
        if not eps:
            return
        buf, bounds, dgrams = codec.frame_batch(
            [ep.fr for ep in eps], endpoint, msgid, payload, pstart, psize, MAX_DATAGRAM
        )
        now = time.monotonic()
        dests = [self._dests(ep, now) for ep in eps]
        view = memoryview(buf)
        sent = 0
        for lo, hi, e in dgrams:
            sendto = eps[e].sock.sendto
            for dest in dests[e]:
                try:
                    sendto(view[lo:hi], dest)
                except OSError:
                    self.counters.bump("send error", str(dest))
                sent += hi - lo
        copies = [len(d) for d in dests]
        if copies.count(1) == len(copies):  # the common case: the GCS is every endpoint's one peer
            self.messages_sent += int(endpoint.shape[0])
        else:
            self.messages_sent += int(np.asarray(copies, dtype=np.int64)[endpoint].sum())
        self.bytes_sent += sent
        if self.tlog is not None:
            for k in range(len(bounds) - 1):
                self.tlog.write(buf[bounds[k] : bounds[k + 1]])

    def _send_status(self, status) -> None:
        """The status closes the batch; a lockstep reply goes to whoever asked (the GCS's clock socket)."""
        to = self.requester if status[1][0] and self.requester is not None else None
        self.send(self.clock, [status], to=to)

    def _resend(self, request_id: int | None = None) -> None:
        """The last batch again; its status answering ``request_id`` when given (a repeated real-time reset)."""
        assert self.last_batch is not None
        _, plan, status = self.last_batch
        self._send_plan(plan)
        self._send_status(status if request_id is None else (status[0], (request_id, *status[1][1:])))

    def _status(self, request_id: int, state: int, n_msgs: int, addr) -> None:
        w = self.world
        self.send(
            self.clock,
            [
                (
                    54006,
                    (
                        request_id,
                        w.tick,
                        0.0,
                        self.dt_s,
                        w.n_allies,
                        w.n_gr,
                        int((~w.enemies.functional).sum()),
                        int((~w.allies.functional).sum()),
                        n_msgs,
                        codec.OUTCOME_CODES[w.outcome],
                        state,
                        self.session,
                        self.trial,
                    ),
                )
            ],
            to=addr,
        )

    def _announce(self) -> None:
        """CUAS_SCENARIO: what this swarm runs (scenario, trial, seed, fleet), to the GCS and the
        clock's peers."""
        if self._text is None or self._text[0] is not self.scenario:
            self._text = (self.scenario, scenario_text(self.scenario))
        w = self.world
        self.send(
            self.clock,
            codec.scenario_announcement(
                self._text[1],
                name=self.scenario.name,
                seed=int(w.seed),
                session=self.session,
                trial=self.trial,
                speedup=0.0 if self.cfg.lockstep else self.cfg.speedup,
                n_allies=w.n_allies,
                n_sensors=w.n_gr,
            ),
        )


def trial_seed(seed: int | None) -> int:
    """The seed a trial runs with: the one asked for, or a fresh one (announced, so the trial can be replayed)."""
    return secrets.randbits(31) if seed is None else int(seed)
