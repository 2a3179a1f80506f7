"""The ally drones as autopilots, and the ground radars as sensor endpoints (docs/design.md, section 3).

``AllyAutopilots`` holds the autopilot side of every ally as arrays (mode, armed, last setpoint,
failsafe state, parameters) and answers the MAVLink a ground station sends: HEARTBEAT, PARAM_*,
COMMAND_LONG (an ACK for everything), SET_MODE, SET_POSITION_TARGET_LOCAL_NED, the dialect's
per-tick commands. It behaves like ArduCopter (``MAV_AUTOPILOT_ARDUPILOTMEGA``, copter flight
modes in ``custom_mode``): GUIDED takes velocity setpoints, a setpoint older than
``GUID_TIMEOUT`` holds position, and with ``FS_GCS_ENABLE`` the GCS-loss failsafe holds after
``FS_GCS_TIMEOUT`` without a GCS heartbeat, returns home ``FS_GCS_HOLD`` seconds later and
resumes GUIDED (holding until a new setpoint) when the GCS is back.

``world_wire`` turns a world's tick into the values that cross the wire (``wire_args`` gathers
what it reads). The swarm packs them straight into its batch's payloads and the in-process link
into the GCS's view, each in one compiled pass (``codec.batch_payload``, ``kernels.inproc_view``)
that the tests hold to ``world_wire``, so both links give the same ``TickData``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from sim_vehicles.intake import (
    CommandRows,
    CommandRule,
    CommandTargets,
    SetpointRows,
    Setpoints,
    apply_commands,
    apply_setpoints,
)
from sim_vehicles.protocol import codec
from sim_vehicles.world import AllyActions, World

FS_NONE, FS_HOLD, FS_RTL = 0, 1, 2
_FIRE_BITS = codec.E_EMP | codec.E_JAM | codec.E_SPOOF | codec.E_HACK  # the effectors, fired once

# (name, default, low, high); values are REAL32 on the wire
PARAM_SPECS = (
    ("SYSID_THISMAV", None, 1.0, 255.0),
    ("SYSID_MYGCS", 255.0, 1.0, 255.0),
    ("FS_GCS_ENABLE", 1.0, 0.0, 1.0),
    ("FS_GCS_TIMEOUT", 5.0, 0.5, 120.0),
    ("FS_GCS_HOLD", 5.0, 0.0, 600.0),
    ("GUID_TIMEOUT", 3.0, 0.1, 60.0),
    ("WPNAV_SPEED", None, 0.0, 100000.0),
    ("CUAS_TLM_HZ", 4.0, 0.0, 50.0),
)
PARAM_NAMES = tuple(p[0] for p in PARAM_SPECS)

HEARTBEAT, SYS_STATUS, ATTITUDE, LOCAL_POSITION_NED, GLOBAL_POSITION_INT = 0, 1, 30, 32, 33
HOME_POSITION, AUTOPILOT_VERSION, EXTENDED_SYS_STATE = 242, 148, 245
STREAMABLE = (
    HEARTBEAT,
    SYS_STATUS,
    ATTITUDE,
    LOCAL_POSITION_NED,
    GLOBAL_POSITION_INT,
    HOME_POSITION,
    EXTENDED_SYS_STATE,
)

SENSORS_PRESENT = (
    1
    | 2
    | 4
    | 8
    | 32  # gyro, accel, mag, baro, GPS
    | 1024
    | 2048
    | 4096
    | 16384
    | 32768  # rate, attitude, yaw, xy control, motor outputs
)


def wire_args(world: World) -> codec.WorldValues:
    """The world's argument of ``kernels.wire_values`` (and the first one of ``inproc_view``):
    the allies' state, the ground radars' positions, the tick's detections and sensor table, and
    the detections' resolution on the wire (the last one)."""
    a, det = world.allies, world.detections
    i64 = np.int64
    res = codec.det_resolution_mm(float(det.sensors.range_m.max()) if len(det.sensors) else 0.0)
    return codec.WorldValues(
        a.pos_m,
        a.vel_m_s,
        a.heading_rad,
        a.eo_rad,
        a.functional,
        a.radar_on,
        a.emp_used,
        a.gcs_controlled,
        codec.ALLY_BITS,
        world._gr_pos,
        np.asarray(det.det_sensor, dtype=i64),
        det.det_pos_m,
        np.asarray(det.det_payload, dtype=i64),
        np.asarray(det.sensors.kind, dtype=i64),
        np.asarray(det.sensors.owner, dtype=i64),
        res,
    )


def world_wire(world: World, ally_rewards) -> tuple[codec.AllyWire, np.ndarray, np.ndarray, codec.DetWire]:
    """A tick as it crosses the wire: ally telemetry, ground radar positions and activity, detections.

    The telemetry as float32 keeps it with its status bits, and the detections quantised against
    the radars' float32 positions and the telemetry's, in one compiled pass
    (``kernels.wire_values``; the test of the tick's values holds it to the codec's array formulas)."""
    n_gr, n = world.n_gr, world.n_allies
    args = wire_args(world)
    res = args[-1]
    cols, flags, spos, endpoint, offsets, info = codec.framing_kernels().wire_values(args)
    allies = codec.AllyWire(
        north_m=cols[0],
        east_m=cols[1],
        vn_m_s=cols[2],
        ve_m_s=cols[3],
        yaw_rad=cols[4],
        eo_rad=cols[5],
        reward=np.asarray(ally_rewards, dtype=np.float64).copy(),
        flags=flags,
    )
    dw = codec.DetWire(
        res_mm=res,
        endpoint=endpoint,
        offsets=offsets,
        info=info,
        bounds=np.searchsorted(endpoint, np.arange(n_gr + n + 1)),
    )
    return allies, spos[:n_gr].copy(), world.detections.sensor_active[:n_gr].copy(), dw


@dataclass
class Counters:
    """Bad input seen by the vehicles: counted, ignored, logged once per kind."""

    counts: dict = field(default_factory=dict)
    logged: set = field(default_factory=set)

    def bump(self, kind: str, detail: str = "") -> None:
        self.counts[kind] = self.counts.get(kind, 0) + 1
        if kind not in self.logged:
            self.logged.add(kind)
            import sys

            print(
                f"cuas swarm: ignored {kind}{': ' + detail if detail else ''} (counted; logged once)", file=sys.stderr
            )


class AllyAutopilots:
    """The autopilot state of N ally vehicles (sysid i + 1) and their MAVLink behaviour."""

    def __init__(self, d, world: World, counters: Counters, *, lockstep: bool) -> None:
        self.d = d
        self.counters = counters
        self.lockstep = lockstep
        self.reset(world)

    def reset(self, world: World) -> None:
        n = world.n_allies
        self.world = world
        self.n = n
        p = world.params
        self.v_max = p.v_sr_max_m_s
        self.v_as = p.v_as_max_rad_s
        self.mode = np.full(n, codec.MODE_GUIDED)
        self.armed = np.ones(n, dtype=bool)
        self.sp_vn = np.zeros(n)
        self.sp_ve = np.zeros(n)
        self.sp_yaw_rate = np.zeros(n)
        self.sp_time_s = np.full(n, -np.inf)  # simulation time of the last setpoint
        self.sp_stamp_ms = np.full(n, -1, dtype=np.int64)
        self.cmd_tick = np.full(n, -1, dtype=np.int64)
        self.eo_rate = np.zeros(n)
        self.radar_on = np.ones(n, dtype=bool)
        self.fire = np.zeros(n, dtype=np.uint8)  # effector bits for the next tick only
        self.gcs_seen = np.zeros(n, dtype=bool)
        self.gcs_hb_wall = np.zeros(n)
        self.fs = np.full(n, FS_NONE)
        self.fs_since_wall = np.zeros(n)
        speed_cm = self.v_max * 100.0
        self.params = []
        for i in range(n):
            vals = {}
            for name, default, _, _ in PARAM_SPECS:
                vals[name] = (
                    float(i + 1) if name == "SYSID_THISMAV" else (speed_cm if name == "WPNAV_SPEED" else default)
                )
            self.params.append(vals)
        self.intervals = [dict() for _ in range(n)]  # msgid -> seconds (set by SET_MESSAGE_INTERVAL)
        self._param_arrays: dict[str, np.ndarray] = {}

    def param_array(self, name: str) -> np.ndarray:
        """One parameter of every vehicle, (N,) (cached until a PARAM_SET changes it)."""
        a = self._param_arrays.get(name)
        if a is None:
            a = self._param_arrays[name] = np.array([pv[name] for pv in self.params], dtype=np.float64)
        return a

    # -- incoming -------------------------------------------------------------------------

    def handle(self, i: int, msg, now_wall: float) -> list:
        """React to one message for ally ``i``; returns the replies to send from its endpoint."""
        d = self.d
        mid = msg._header.msgId if hasattr(msg, "_header") else -1
        sysid = i + 1
        if mid == HEARTBEAT:
            if msg.type == d.MAV_TYPE_GCS:
                self.gcs_seen[i] = True
                self.gcs_hb_wall[i] = now_wall
                if self.fs[i] != FS_NONE:
                    self.fs[i] = FS_NONE
                    self.mode[i] = codec.MODE_GUIDED
                    self.sp_time_s[i] = -np.inf  # hold until a new setpoint
            return []
        target = getattr(msg, "target_system", None)
        if target is not None and target not in (0, sysid):
            self._elsewhere(target, sysid)
            return []
        if mid == 84:  # SET_POSITION_TARGET_LOCAL_NED
            self.setpoint(i, msg.time_boot_ms, msg.coordinate_frame, msg.type_mask, msg.vx, msg.vy, msg.yaw_rate)
            return []
        if mid == 54003:  # CUAS_ALLY_COMMAND
            self.ally_command(i, msg.tick, msg.eo_rate, msg.flags)
            return []
        if mid == 76:  # COMMAND_LONG
            return self._command(i, msg)
        if mid == 75:  # COMMAND_INT
            return [
                d.MAVLink_command_ack_message(
                    msg.command, d.MAV_RESULT_UNSUPPORTED, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
                )
            ]
        if mid == 21:  # PARAM_REQUEST_LIST
            return [self._param_value(i, k) for k in range(len(PARAM_NAMES))]
        if mid == 20:  # PARAM_REQUEST_READ
            name = _pname(msg.param_id)
            k = PARAM_NAMES.index(name) if name in PARAM_NAMES else msg.param_index
            if 0 <= k < len(PARAM_NAMES) and (name in PARAM_NAMES or msg.param_index >= 0):
                return [self._param_value(i, k)]
            return []
        if mid == 23:  # PARAM_SET
            name = _pname(msg.param_id)
            if name not in PARAM_NAMES:
                return []
            k = PARAM_NAMES.index(name)
            _, _, lo, hi = PARAM_SPECS[k]
            if math.isfinite(msg.param_value) and name != "SYSID_THISMAV":
                self.params[i][name] = float(min(max(msg.param_value, lo), hi))
                self._param_arrays.pop(name, None)
            return [self._param_value(i, k)]
        if mid == 11:  # SET_MODE
            if msg.base_mode & 1:
                self._set_mode(i, msg.custom_mode)
            return []
        if mid == 43:  # MISSION_REQUEST_LIST: no missions on board
            return [
                d.MAVLink_mission_count_message(
                    msg.get_srcSystem(), msg.get_srcComponent(), 0, getattr(msg, "mission_type", 0)
                )
            ]
        return []

    def _elsewhere(self, target: int, sysid: int) -> None:
        """A message for another system reached this vehicle (UDP clients broadcast to every peer)."""
        if 1 <= target <= self.n or target > codec.SENSOR_SYSID_BASE:
            self.counters.counts["for another system"] = self.counters.counts.get("for another system", 0) + 1
        else:
            self.counters.bump("command for a drone that does not exist", f"target {target} at vehicle {sysid}")

    # wire positions of the hot-path messages (flat tuples of ``codec.Framer.parse``)
    def raw(self, i: int, msgid: int, t: tuple) -> None:
        """SET_POSITION_TARGET_LOCAL_NED (84) or CUAS_ALLY_COMMAND (54003) as a wire tuple."""
        if msgid == 84:
            target = t[13]
            if target not in (0, i + 1):
                self._elsewhere(target, i + 1)
                return
            self.setpoint(i, t[0], t[15], t[12], t[4], t[5], t[11])
        elif msgid != 54003:
            self.counters.bump("message a vehicle does not take", f"msgid {msgid} at vehicle {i + 1}")
        else:
            target = t[2]
            if target not in (0, i + 1):
                self._elsewhere(target, i + 1)
                return
            self.ally_command(i, t[0], t[1], t[4])

    def ally_command(self, i: int, tick: int, eo_rate: float, flags: int) -> None:
        if not math.isfinite(eo_rate):
            self.counters.bump("NaN command", f"vehicle {i + 1}")
            return
        self.cmd_tick[i] = tick
        self.eo_rate[i] = eo_rate
        self.radar_on[i] = bool(flags & codec.E_RADAR_ON)
        self.fire[i] = flags & _FIRE_BITS

    def setpoints(self, i: np.ndarray, time_boot_ms, frame, mask, vx, vy, yaw_rate) -> None:
        """``setpoint`` for rows of setpoints in arrival order, with no other message between
        them, applied one after the other in one compiled pass (``intake.apply_setpoints``)."""
        f64, i64 = np.float64, np.int64
        rows = SetpointRows(
            np.asarray(i, dtype=i64),
            np.asarray(time_boot_ms, dtype=i64),
            np.asarray(frame, dtype=i64),
            np.asarray(mask, dtype=i64),
            np.asarray(vx, dtype=f64),
            np.asarray(vy, dtype=f64),
            np.asarray(yaw_rate, dtype=f64),
        )
        out = apply_setpoints(
            rows,
            Setpoints(self.sp_stamp_ms, self.mode, self.sp_vn, self.sp_ve, self.sp_yaw_rate, self.sp_time_s),
            int(codec.MODE_GUIDED),
            float(self.world.t_s),
        )
        if out.any():
            for k in np.flatnonzero(out == 1).tolist():
                self.counters.bump("unsupported setpoint", f"frame {frame[k]} mask {int(mask[k]):#x}")
            for k in np.flatnonzero(out == 2).tolist():
                self.counters.bump("NaN setpoint", f"vehicle {i[k] + 1}")

    def ally_commands(self, i: np.ndarray, tick, eo_rate, flags) -> None:
        """``ally_command`` for rows in arrival order, applied one after the other in one compiled
        pass (``intake.apply_commands``)."""
        rows = CommandRows(
            np.asarray(i, dtype=np.int64),
            np.asarray(tick, dtype=np.int64),
            np.asarray(eo_rate, dtype=np.float64),
            np.asarray(flags, dtype=np.int64),
        )
        out = apply_commands(
            rows,
            CommandTargets(self.cmd_tick, self.eo_rate, self.radar_on, self.fire),
            CommandRule(int(codec.E_RADAR_ON), int(_FIRE_BITS), -np.inf, np.inf),
        )
        for k in np.flatnonzero(out).tolist():
            self.counters.bump("NaN command", f"vehicle {i[k] + 1}")

    def setpoint(self, i: int, time_boot_ms: int, frame: int, mask: int, vx: float, vy: float, yaw_rate: float) -> None:
        if frame != 1 or (mask & 24) == 24:  # LOCAL_NED velocity only
            self.counters.bump("unsupported setpoint", f"frame {frame} mask {mask:#x}")
            return
        if not (math.isfinite(vx) and math.isfinite(vy) and math.isfinite(yaw_rate)):
            self.counters.bump("NaN setpoint", f"vehicle {i + 1}")
            return
        self.sp_stamp_ms[i] = time_boot_ms
        if self.mode[i] != codec.MODE_GUIDED:
            return
        self.sp_vn[i] = vx if not mask & 8 else 0.0
        self.sp_ve[i] = vy if not mask & 16 else 0.0
        self.sp_yaw_rate[i] = yaw_rate if not mask & 2048 else 0.0
        self.sp_time_s[i] = self.world.t_s

    def _set_mode(self, i: int, custom_mode: int) -> bool:
        if custom_mode not in codec.MODE_NAMES:
            return False
        self.mode[i] = custom_mode
        if custom_mode == codec.MODE_GUIDED:
            self.sp_time_s[i] = -np.inf
        return True

    def _command(self, i: int, msg) -> list:
        d = self.d
        c = msg.command
        res = d.MAV_RESULT_ACCEPTED
        extra = []
        functional = bool(self.world.allies.functional[i])
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        if c == d.MAV_CMD_COMPONENT_ARM_DISARM:
            if p[0] >= 0.5:
                self.armed[i] = True
            else:
                res = d.MAV_RESULT_DENIED  # airborne: an ArduCopter refuses to disarm in flight
        elif c == d.MAV_CMD_NAV_TAKEOFF:
            res = d.MAV_RESULT_ACCEPTED if self.armed[i] else d.MAV_RESULT_DENIED
        elif c == d.MAV_CMD_DO_SET_MODE:
            res = d.MAV_RESULT_ACCEPTED if (int(p[0]) & 1 and self._set_mode(i, int(p[1]))) else d.MAV_RESULT_DENIED
        elif c == d.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            self._set_mode(i, codec.MODE_RTL)
        elif c == d.MAV_CMD_NAV_LOITER_UNLIM:
            self._set_mode(i, codec.MODE_LOITER)
        elif c == d.MAV_CMD_SET_MESSAGE_INTERVAL:
            mid = int(p[0])
            if mid not in STREAMABLE:
                res = d.MAV_RESULT_UNSUPPORTED
            elif p[1] < 0:
                self.intervals[i][mid] = math.inf
            elif p[1] == 0:
                self.intervals[i].pop(mid, None)
            else:
                self.intervals[i][mid] = max(p[1] * 1e-6, 0.02)
        elif c == d.MAV_CMD_REQUEST_MESSAGE:
            m = self.message(i, int(p[0]))
            if m is None:
                res = d.MAV_RESULT_UNSUPPORTED
            else:
                extra.append(m)
        elif c == d.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            extra.append(self.message(i, AUTOPILOT_VERSION))
        elif c == d.MAV_CMD_CUAS_EFFECTOR:
            if not functional:
                res = d.MAV_RESULT_DENIED
            else:
                bits = (
                    (p[0] >= 0.5) * codec.E_EMP
                    | (p[1] >= 0.5) * codec.E_JAM
                    | (p[2] >= 0.5) * codec.E_SPOOF
                    | (p[3] >= 0.5) * codec.E_HACK
                )
                self.fire[i] = bits
                self.cmd_tick[i] = self.world.tick
        elif c == d.MAV_CMD_CUAS_SENSOR:
            if not (math.isfinite(p[0]) and math.isfinite(p[1])):
                res = d.MAV_RESULT_DENIED
            else:
                self.radar_on[i] = p[0] >= 0.5
                self.eo_rate[i] = min(max(p[1], -1.0), 1.0)
        else:
            res = d.MAV_RESULT_UNSUPPORTED
        ack = d.MAVLink_command_ack_message(c, res, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())
        return [ack] + extra

    def _param_value(self, i: int, k: int):
        name = PARAM_NAMES[k]
        return self.d.MAVLink_param_value_message(
            name.encode(), self.params[i][name], self.d.MAV_PARAM_TYPE_REAL32, len(PARAM_NAMES), k
        )

    # -- the tick -------------------------------------------------------------------------

    def failsafe(self, now_wall: float) -> None:
        """Advance the GCS-loss failsafe (real time only: in lockstep the GCS drives the clock)."""
        if self.lockstep:
            return
        enabled = self.param_array("FS_GCS_ENABLE") >= 0.5
        timeout = self.param_array("FS_GCS_TIMEOUT")
        hold = self.param_array("FS_GCS_HOLD")
        lost = enabled & self.gcs_seen & (now_wall - self.gcs_hb_wall > timeout)
        start = lost & (self.fs == FS_NONE)
        self.fs[start] = FS_HOLD
        self.fs_since_wall[start] = now_wall
        self.mode[start] = codec.MODE_BRAKE
        to_rtl = lost & (self.fs == FS_HOLD) & (now_wall - self.fs_since_wall > hold)
        self.fs[to_rtl] = FS_RTL
        self.mode[to_rtl] = codec.MODE_RTL

    def actions(self, gr_rate: np.ndarray) -> AllyActions:
        """The actions the vehicles apply this tick (what ``World.step`` gets)."""
        w = self.world
        tick = w.tick
        # the wire's effector bits (``codec.effector_flags``): this tick's effector commands (``fire``
        # holds only _FIRE_BITS) and the radar switch; the setpoints where fresh; then what
        # ``codec.actions_from_wire`` makes of them: one compiled pass (``kernels.vehicle_fields``)
        commands = codec.AutopilotCommands(
            self.cmd_tick,
            self.fire,
            self.radar_on,
            self.mode,
            self.sp_time_s,
            self.param_array("GUID_TIMEOUT"),
            self.sp_vn,
            self.sp_ve,
            self.sp_yaw_rate,
            self.eo_rate,
        )
        vn, ve, sr, rate, eo, fl, gr = codec.framing_kernels().vehicle_fields(
            commands,
            int(tick),
            float(w.t_s),
            np.asarray(gr_rate, dtype=np.float64).reshape(-1),
            float(self.v_max),
            float(self.v_as),
        )
        act = codec.vehicle_actions(vn, ve, sr, rate, eo, fl, gr)
        rtl = self.mode == codec.MODE_RTL
        if rtl.any():
            home = w.allies.home_m[rtl] - w.allies.pos_m[rtl]
            dist = np.linalg.norm(home, axis=1)
            act.speed_ratio[rtl] = np.minimum(1.0, dist / max(self.v_max * w.params.dt_s, 1e-9))
            act.move_angle_rad[rtl] = np.arctan2(home[:, 1], home[:, 0])
        # effector bits fire once
        self.fire[self.cmd_tick <= tick] = 0
        return act

    def commanded(self, tick: int, dt_s: float) -> np.ndarray:
        """Which allies have both of this tick's lockstep commands."""
        return (self.sp_stamp_ms == codec.tick_ms(tick, dt_s)) & (self.cmd_tick == tick)

    # -- outgoing -------------------------------------------------------------------------

    def heartbeat(self, i: int):
        d = self.d
        base = d.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | d.MAV_MODE_FLAG_STABILIZE_ENABLED
        if self.mode[i] == codec.MODE_GUIDED:
            base |= d.MAV_MODE_FLAG_GUIDED_ENABLED
        if self.armed[i]:
            base |= d.MAV_MODE_FLAG_SAFETY_ARMED
        if not self.world.allies.functional[i]:
            state = d.MAV_STATE_FLIGHT_TERMINATION
        elif self.fs[i] != FS_NONE:
            state = d.MAV_STATE_CRITICAL
        else:
            state = d.MAV_STATE_ACTIVE
        return d.MAVLink_heartbeat_message(
            d.MAV_TYPE_QUADROTOR, d.MAV_AUTOPILOT_ARDUPILOTMEGA, base, int(self.mode[i]), state, 3
        )

    def global_positions(self) -> list[tuple]:
        """GLOBAL_POSITION_INT of every ally as its declared values (time_boot_ms, lat, lon, alt,
        relative_alt, vx, vy, vz, hdg), computed for all at once (the 4 Hz stream of each)."""
        w = self.world
        a = w.allies
        t_ms = codec.tick_ms(w.tick, w.params.dt_s)
        lat, lon = codec.local_to_geodetic(a.pos_m)
        yaw = codec.heading_to_yaw(a.heading_rad).tolist()
        alt, rel = int((codec.ORIGIN_ALT_M + codec.FLIGHT_ALT_M) * 1000), int(codec.FLIGHT_ALT_M * 1000)
        return [
            (
                t_ms,
                int(round(la * 1e7)),
                int(round(lo * 1e7)),
                alt,
                rel,
                int(round(vn * 100)),
                int(round(ve * 100)),
                0,
                int(round(math.degrees(y) * 100)) % 36000,
            )
            for la, lo, y, vn, ve in zip(
                lat.tolist(), lon.tolist(), yaw, a.vel_m_s[:, 1].tolist(), a.vel_m_s[:, 0].tolist()
            )
        ]

    def message(self, i: int, mid: int):
        """One telemetry message of ally ``i`` (for streams and REQUEST_MESSAGE); None if unknown."""
        d = self.d
        w = self.world
        a = w.allies
        t_ms = codec.tick_ms(w.tick, w.params.dt_s)
        if mid == HEARTBEAT:
            return self.heartbeat(i)
        if mid == SYS_STATUS:
            health = SENSORS_PRESENT if a.functional[i] else 0
            return d.MAVLink_sys_status_message(
                SENSORS_PRESENT, SENSORS_PRESENT, health, 0, 65535, -1, -1, 0, 0, 0, 0, 0, 0
            )
        if mid == ATTITUDE:
            yaw = float(codec.heading_to_yaw(a.heading_rad[i]))
            return d.MAVLink_attitude_message(t_ms, 0.0, 0.0, yaw, 0.0, 0.0, 0.0)
        if mid == LOCAL_POSITION_NED:
            return d.MAVLink_local_position_ned_message(
                t_ms, a.pos_m[i, 1], a.pos_m[i, 0], -codec.FLIGHT_ALT_M, a.vel_m_s[i, 1], a.vel_m_s[i, 0], 0.0
            )
        if mid == GLOBAL_POSITION_INT:
            return d.MAVLink_global_position_int_message(*self.global_positions()[i])
        if mid == HOME_POSITION:
            lat, lon = codec.local_to_geodetic(a.home_m[i])
            return d.MAVLink_home_position_message(
                int(round(lat[0] * 1e7)),
                int(round(lon[0] * 1e7)),
                int(codec.ORIGIN_ALT_M * 1000),
                a.home_m[i, 1],
                a.home_m[i, 0],
                0.0,
                [1.0, 0.0, 0.0, 0.0],
                0.0,
                0.0,
                0.0,
                int(w.t_s * 1e6),
            )
        if mid == EXTENDED_SYS_STATE:
            return d.MAVLink_extended_sys_state_message(0, d.MAV_LANDED_STATE_IN_AIR)
        if mid == AUTOPILOT_VERSION:
            caps = (
                d.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | d.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | d.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
            )
            return d.MAVLink_autopilot_version_message(
                caps, 0x04050000 | 255, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, i + 1, [0] * 18
            )
        return None


def _pname(raw) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return raw.rstrip("\x00")
