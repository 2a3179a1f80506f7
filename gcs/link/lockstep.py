"""The link's requests to the swarm's clock: a reset, a lockstep step, each sent and retried
with the same request id until its status and whole batch are in (``Lockstep``, a part of
``MavlinkLink``).
"""

from __future__ import annotations

import time

from gcs.link.wire import STATE_REALTIME
from sim_vehicles.errors import LinkError
from sim_vehicles.protocol import codec
from sim_vehicles.ticks import TickData
from sim_vehicles.world import AllyActions


class Lockstep:
    """``MavlinkLink``'s clock requests: ``reset`` and the lockstep ``step``."""

    def _clock(
        self, op: int, *, seed: int | None = None, tick: int = 0, n_commands: int = 0, scenario: str = ""
    ) -> tuple:
        """A CUAS_CLOCK request as ``(msgid, field values in declaration order)``, which ``_send``
        frames directly (``Framer.encode``: the bytes pymavlink's message would pack to)."""
        return (
            54005,
            (
                0 if seed is None else int(seed) & 0xFFFFFFFFFFFFFFFF,
                self.request_id,
                tick,
                n_commands,
                codec.CLOCK_SYSID,
                codec.CLOCK_COMPID,
                op,
                int(seed is not None),
                scenario.encode()[:64],
            ),
        )

    def _exchange(
        self, sends: list, tick_expected: int | None, commands: tuple | None = None, watch: bool = True
    ) -> tuple:
        """Send (the ``commands`` plan, then ``sends``, the last of them to the clock), wait for the
        status of ``self.request_id`` and its full batch; retry on loss. ``watch``: a newer trial
        on the link ends the wait (``TrialChanged``)."""
        rid = self.request_id
        got_at = 0.0  # when the reply came
        for attempt in range(self.retries + 1):
            if attempt:
                self.retransmits += 1
            if commands is not None:
                self._send_commands(commands)
            for addr, msgs in sends[:-1]:
                self._send(addr, msgs)
            self._send(sends[-1][0], sends[-1][1], sock=self.ctrl)
            deadline = time.monotonic() + self.step_timeout_s
            while True:
                st = self._status.get(rid)
                if st is not None:
                    if st.state == 1:  # INCOMPLETE: commands lost, resend them
                        del self._status[rid]
                        break
                    if st.state in (2, 3):
                        raise LinkError(f"swarm refused request {rid} (state {st.state}, tick {st.tick})")
                    b = self._batches.get(st.tick)
                    if (b.size() if b else 0) >= st.n_msgs and self._batch_complete(st, b):
                        del self._status[rid]
                        return st, b
                    got_at = got_at or time.monotonic()
                    if st.state == STATE_REALTIME and time.monotonic() - got_at >= self._grace_s():
                        del self._status[rid]  # a real-time reset: its first tick goes as the others (``wait_tick``)
                        return st, b
                elif watch and self._next is not None:
                    raise self._change_error()
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                if st is None:
                    self._wait_ctrl(min(left, 0.05))
                    self.pump(0.0)
                else:  # status here, batch not yet: give stragglers a moment
                    self.pump(min(left, 0.01))
            if st is not None and st.state == 0:
                sends, commands = sends[-1:], None  # the batch was incomplete: the repeated request gets it again
        raise LinkError(f"swarm not answering request {rid} after {self.retries} retries" + self._signing_hint())

    def reset(self, seed: int | None) -> TickData:
        """Start a new trial with ``seed`` (None: the swarm draws one), of the link's scenario if it
        was made with one, else of the swarm's own; returns tick 1's data. Whether the swarm runs
        lockstep or real time is read from its reply (``realtime``)."""
        if self.scenario is None:
            self.wait_for_swarm()
        else:
            self.wait_for_clock()
        self.request_id += 1
        self.pump(0.0)  # what has come is of the trial before: filed now, then dropped with it
        self._batches.clear()
        self._rt_status.clear()
        self._next = None  # this reset starts the trial to play
        # the new trial may have more allies than the last: accept every id until its status
        self._max_ally, self._max_sensor = codec.MAX_ALLIES, codec.CLOCK_SYSID - 1
        clock = self.vehicles[codec.CLOCK_SYSID].addr
        msg = self._clock(1, seed=seed, scenario=self.scenario_ref)
        st, b = self._exchange([(clock, [msg])], None, watch=False)
        self._enter(
            st.key,
            {t: x for t, x in self._next[1].items() if t > st.tick}
            if self._next is not None and self._next[0] == st.key
            else {},
            keep=(st.tick,),
        )
        self.realtime = st.state == STATE_REALTIME
        if self.realtime and not self._batch_complete(st, b):  # datagrams lost: as any real-time tick
            self._rt_status[st.tick] = st
            self._rt_arrived[st.tick] = 0.0
            return self.wait_tick(after=st.tick - 1)
        if self.realtime:
            self._keep_fill(st, b)
        return self._tick_data(st, b)

    def step(self, commands: AllyActions) -> TickData:
        """Send this tick's commands; lockstep: advance one tick; real time: the next tick
        (``send`` then ``wait_tick``)."""
        if self.tick is None:
            raise LinkError("MavlinkLink.step before reset")
        if self.realtime:
            return self.wait_tick(after=self.send(commands))
        k = self.tick
        plan = self._plan_commands(commands)
        self.request_id += 1
        clock = self.vehicles[codec.CLOCK_SYSID].addr
        st, b = self._exchange([(clock, [self._clock(0, tick=k, n_commands=len(plan[0]))])], k + 1, plan)
        return self._tick_data(st, b)
