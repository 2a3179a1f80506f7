"""A tick's batch: the per-tick messages filed by tick, when a batch is complete, and a complete
batch into ``TickData`` (``BatchReader``, a part of ``MavlinkLink``).
"""

from __future__ import annotations

import numpy as np

from gcs.link.wire import ALLY_DTYPE, ALLY_PARTS_AT, ATT_DTYPE, LPN_DTYPE
from sim_vehicles.protocol import codec
from sim_vehicles.ticks import GR_CODE, SLOT_BITS, SLOT_CODES, STATUS_BITS, TickData, assemble_tick, tick_data_from_wire


class _Batch:
    __slots__ = ("lpn", "att", "ally", "sensor", "det", "count")

    def __init__(self) -> None:
        self.lpn: dict = {}
        self.att: dict = {}
        self.ally: dict = {}
        self.sensor: dict = {}
        self.det: dict = {}

    def size(self) -> int:
        return len(self.lpn) + len(self.att) + len(self.ally) + len(self.sensor) + len(self.det)


class BatchReader:
    """``MavlinkLink``'s batches read: complete or not, and into ``TickData``."""

    def _batch_complete(self, st, b) -> bool:
        if b is None:
            return st.n_allies == 0 and st.n_sensors == 0
        n, g = st.n_allies, st.n_sensors
        if len(b.ally) < n or len(b.lpn) < n or len(b.att) < n or len(b.sensor) < g:
            return False
        ip = ALLY_PARTS_AT
        for s in range(1, n + 1):
            a = b.ally.get(s)
            if a is None or s not in b.lpn or s not in b.att:
                return False
            for p in range(a[ip]):
                if (s, p) not in b.det:
                    return False
        for k in range(g):
            s = codec.SENSOR_SYSID_BASE + 1 + k
            ss = b.sensor.get(s)
            if ss is None:
                return False
            for p in range(ss[5]):
                if (s, p) not in b.det:
                    return False
        return True

    def _tick_data(self, st, b: _Batch) -> TickData:
        n, g = st.n_allies, st.n_sensors
        self.n_allies, self.n_sensors = n, g
        self._max_ally, self._max_sensor = n, codec.SENSOR_SYSID_BASE + g
        self.dt_s = st.dt_s
        self.tick = st.tick
        allies = range(1, n + 1)
        lpn, att, ally = b.lpn, b.att, b.ally
        lp = np.frombuffer(b"".join([lpn[s] for s in allies]), dtype=LPN_DTYPE)
        at = np.frombuffer(b"".join([att[s] for s in allies]), dtype=ATT_DTYPE)
        al = np.frombuffer(b"".join([ally[s] for s in allies]), dtype=ALLY_DTYPE)
        radars = range(codec.SENSOR_SYSID_BASE + 1, codec.SENSOR_SYSID_BASE + 1 + g)
        sens = [b.sensor[s] for s in radars]
        gr_pos = np.array([[m[1], m[2]] for m in sens], dtype=np.float64).reshape(-1, 2)
        gr_active = np.array([bool(m[4]) for m in sens], dtype=bool)
        parts = [m[5] for m in sens] + al["det_parts"].tolist()
        det_msgs = b.det
        payloads = [det_msgs[(s, p)] for s, c in zip((*radars, *allies), parts) for p in range(c)]
        rec = np.frombuffer(b"".join(payloads), dtype=codec.DET_DTYPE)
        res_mm = int(rec["res_mm"][0]) if payloads else 100
        link_up, since = self.heartbeat_states(n)
        for t in [t for t in self._batches if t <= st.tick]:
            del self._batches[t]
        # tick_data_from_wire's values in one compiled pass (kernels.wire_view; the same bits,
        # tests/gcs/test_link_receive.py), but for detections out of slot order (a third party's)
        ok, pos, vel, heading, eo, state, spos, lens, codes, fpos, payload, owner, ally_i, slot = (
            codec.framing_kernels().wire_view(
                codec.AllyFields(lp["x"], lp["y"], lp["vx"], lp["vy"], at["yaw"], al["eo_rad"], al["flags"]),
                gr_pos,
                gr_active,
                rec,
                np.asarray(parts, dtype=np.int64),
                res_mm,
                codec.ViewCodes(STATUS_BITS, SLOT_BITS, SLOT_CODES, GR_CODE),
            )
        )
        if ok:
            data = assemble_tick(
                st.tick,
                st.tick * st.dt_s,
                g,
                pos,
                vel,
                heading,
                eo,
                state,
                spos,
                lens,
                codes,
                fpos,
                payload,
                owner,
                ally_i,
                slot,
                al["reward"].astype(np.float64),
                codec.OUTCOME_NAMES.get(st.outcome),
                st.team_reward,
                st.neutralized,
                st.allies_lost,
                link_up,
                since,
            )
        else:
            data = self._tick_data_from_wire(st, lp, at, al, sens, gr_pos, gr_active, payloads, parts, link_up, since)
        self._last_status = data.status
        return data

    def _tick_data_from_wire(
        self, st, lp, at, al, sens, gr_pos, gr_active, payloads, parts, link_up, since
    ) -> TickData:
        """``_tick_data`` through ``tick_data_from_wire`` (detections out of slot order)."""
        n, g = st.n_allies, st.n_sensors
        f64 = np.float64
        aw = codec.AllyWire(
            north_m=lp["x"].astype(f64),
            east_m=lp["y"].astype(f64),
            vn_m_s=lp["vx"].astype(f64),
            ve_m_s=lp["vy"].astype(f64),
            yaw_rad=at["yaw"].astype(f64),
            eo_rad=al["eo_rad"].astype(f64),
            reward=al["reward"].astype(f64),
            flags=al["flags"].copy(),
        )
        res_mm, offsets, info, counts = codec.detections_from_payloads(payloads, parts)
        det = codec.DetWire(
            res_mm=res_mm,
            endpoint=np.repeat(np.arange(g + n), counts),
            offsets=offsets.reshape(-1, 2),
            info=info,
            bounds=np.concatenate(([0], np.cumsum(counts))).astype(np.int64),
        )
        return tick_data_from_wire(
            st.tick,
            st.dt_s,
            aw,
            gr_pos,
            gr_active,
            det,
            codec.OUTCOME_NAMES.get(st.outcome),
            st.team_reward,
            st.neutralized,
            st.allies_lost,
            link_up,
            since,
        )
