"""Real-time ticks through loss: the next tick whose status came, given once its batch is in,
or after a grace with each missing state message repeated from the vehicle's last (``RealTime``,
a part of ``MavlinkLink``).
"""

from __future__ import annotations

import time

import numpy as np

from gcs.link.batches import _Batch
from gcs.link.wire import ALLY_DTYPE, ALLY_PARTS_AT
from sim_vehicles.errors import LinkError
from sim_vehicles.protocol import codec
from sim_vehicles.ticks import TickData


class RealTime:
    """``MavlinkLink``'s real-time ticks (``wait_tick``), patched and kept-fill."""

    def wait_tick(self, after: int, timeout_s: float | None = None) -> TickData:
        """Real time: the first tick later than ``after`` whose status came. A real-time swarm
        sends each datagram once: a tick whose batch lost some (a lossy link) is given once its
        status is older than ``_grace_s`` or a later status came, with each missing message
        replaced by that vehicle's last one of this trial (``_patched``: its reward 0, its
        detections none); a tick that cannot be (a vehicle not heard yet in this trial) is
        skipped, its messages kept for the next."""
        deadline = time.monotonic() + (timeout_s if timeout_s is not None else max(5.0, 3 * self.dt_s * 10))
        while time.monotonic() < deadline:
            if self._next is not None and self.trial_key is not None:
                raise self._change_error()
            now = time.monotonic()
            waiting = sorted(t for t in self._rt_status if t > after)
            for j, t in enumerate(waiting):
                st = self._rt_status[t]
                b = self._batches.get(t) or _Batch()
                complete = self._batch_complete(st, b)
                if not complete and j == len(waiting) - 1 and now - self._rt_arrived.get(t, now) < self._grace_s():
                    break  # the newest status: stragglers may still come
                if not complete:
                    pb = self._patched(st, b)
                    if pb is None:  # a vehicle with nothing yet in this trial: its next tick may do
                        self._keep_fill(st, b)
                        del self._rt_status[t]
                        continue
                    self.patched_ticks += 1
                for old in [x for x in self._rt_status if x <= t]:
                    del self._rt_status[old]
                self._keep_fill(st, b)
                return self._tick_data(st, b if complete else pb)
            self.pump(0.02 if not waiting else min(0.02, self._grace_s()))
        raise LinkError(f"no tick after {after} within the timeout")

    def _grace_s(self) -> float:
        """How long a real-time tick's batch may trail its status (the last datagram the swarm sends
        of a tick: what has not come by then was lost, unless a proxy reorders): 2 % of a tick
        period, 2-20 ms."""
        info = self.announced.get(self.trial_key) if self.trial_key else None
        period = self.dt_s / info.speedup if info is not None and info.realtime else self.dt_s
        return min(max(0.02 * period, 0.002), 0.02)

    def _keep_fill(self, st, b: _Batch) -> None:
        """The vehicles' states of this tick, for the ticks that will lack them (``_patched``)."""
        f = self._fill
        for s in range(1, st.n_allies + 1):
            for kind, slot in (("lpn", b.lpn), ("att", b.att), ("ally", b.ally)):
                m = slot.get(s)
                if m is not None:
                    f[(kind, s)] = m
        for k in range(st.n_sensors):
            m = b.sensor.get(codec.SENSOR_SYSID_BASE + 1 + k)
            if m is not None:
                f[("sensor", codec.SENSOR_SYSID_BASE + 1 + k)] = m

    def _patched(self, st, b: _Batch) -> _Batch | None:
        """A complete batch from an incomplete one: a missing LOCAL_POSITION_NED, ATTITUDE,
        CUAS_ALLY_STATE or CUAS_SENSOR_STATE is the vehicle's last of this trial (a state message
        repeated: its reward 0 and no detections), the detection parts that came are kept; None
        if some vehicle has not been heard yet in this trial."""
        f = self._fill
        out = _Batch()
        for s in range(1, st.n_allies + 1):
            for kind, src, dst in (("lpn", b.lpn, out.lpn), ("att", b.att, out.att)):
                m = src.get(s)
                if m is None:
                    m = f.get((kind, s))
                    if m is None:
                        return None
                dst[s] = m
            m = b.ally.get(s)
            if m is None:
                m = f.get(("ally", s))
                if m is None:
                    return None
                r = np.frombuffer(m, dtype=ALLY_DTYPE).copy()
                r["reward"], r["det_parts"] = 0.0, 0
                out.ally[s] = r.tobytes()
            else:
                out.ally[s] = self._parts_that_came(s, m, ALLY_PARTS_AT, b, out)
        for k in range(st.n_sensors):
            s = codec.SENSOR_SYSID_BASE + 1 + k
            m = b.sensor.get(s)
            if m is None:
                m = f.get(("sensor", s))
                if m is None:
                    return None
                out.sensor[s] = (*m[:4], 0, 0)  # not active, no detections
            else:
                out.sensor[s] = self._parts_that_came(s, m, None, b, out)
        return out

    @staticmethod
    def _parts_that_came(s: int, state, parts_at: int | None, b: _Batch, out: _Batch):
        """``state`` (an ally's payload bytes, or a sensor's wire tuple) with its detection parts
        counted again over those in ``b``, which go to ``out`` numbered in order."""
        n = state[parts_at] if parts_at is not None else state[5]
        came = [p for p in range(n) if (s, p) in b.det]
        for j, p in enumerate(came):
            out.det[(s, j)] = b.det[(s, p)]
        if len(came) == n:
            return state
        if parts_at is None:
            return (*state[:5], len(came))
        return state[:parts_at] + bytes([len(came)]) + state[parts_at + 1 :]
