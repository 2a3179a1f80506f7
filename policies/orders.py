"""The operator's order language: commands parsed into typed values, scripts, standing orders.

This module only parses, queues and keeps orders. Applying a command (an operator outranks the expert and
the AI for a drone until ``release``) is the supervision layer's job; it drains a
``CommandSource`` once per tick with ``poll(tick, t_s)``, which never blocks.

Drones are named by their sysid ``D`` (1..N, the ally with index D - 1), as a number or as
``status`` prints it (``D2``). Angles are in degrees, counter-clockwise from +x (east), like the
world's ``move_angle_rad``. A track is designated by its id, as a number or as ``tracks`` prints
it (``7`` or ``T7``), or, for scripts that cannot know ids in advance, by ``nearest X Y`` (the
confirmed track nearest a point) or ``bearing DEG [TOL]`` (the confirmed track nearest the
restricted area within TOL degrees, default 30, of that bearing seen from the area's centre);
``resolve_track`` turns a designation into a track id on the tracks of the tick.

Sources: ``ScriptSource`` (``--script NAME|FILE``, lines ``@TICK command`` or ``@T=SECONDSs
command``) here; the console's ``LineSource`` (typed or piped lines) and ``Sources`` (several at
once) are in ``gcs.console``. ``StandingOrders`` keeps what the
commands leave standing (designations, takeover, vel, goto) and re-evaluates it each tick for
the supervision layer. See ``docs/gcs.md``.
"""

from __future__ import annotations

import math
import re
import shlex
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import ClassVar, Protocol, Sequence

import numpy as np

from sim_vehicles.errors import UserError

EFFECTORS = ("emp", "jam", "spoof", "hack")
PAYLOAD_NAMES = {-1: "?", 0: "safe", 1: "unknown", 2: "moderate", 3: "dangerous"}
DEFAULT_BEARING_TOL_DEG = 30.0


class CommandError(ValueError):
    """A line that is not a valid command; the message is one line of help."""


def plural(n: int, noun: str, nouns: str | None = None) -> str:
    """``n`` and the noun in the number it takes: ``1 track``, ``2 tracks``, ``1 enemy``, ``0 enemies``.

    ``nouns``: the plural when it is not ``noun + "s"``.
    """
    return f"{n} {noun if n == 1 else (nouns if nouns is not None else noun + 's')}"


# -- track designations ----------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class TrackId:
    """A track by its id."""

    id: int

    def __str__(self) -> str:
        return str(self.id)


@dataclass(frozen=True, kw_only=True)
class NearestTrack:
    """The confirmed track nearest the point (x_m, y_m)."""

    x_m: float
    y_m: float

    def __str__(self) -> str:
        return f"nearest {self.x_m:g} {self.y_m:g}"


@dataclass(frozen=True, kw_only=True)
class BearingTrack:
    """The confirmed track nearest the area within ``tol_deg`` of ``bearing_deg`` seen from its centre."""

    bearing_deg: float
    tol_deg: float = DEFAULT_BEARING_TOL_DEG

    def __str__(self) -> str:
        return f"bearing {self.bearing_deg:g} {self.tol_deg:g}"


TrackRef = TrackId | NearestTrack | BearingTrack


def resolve_track(
    ref: TrackRef,
    track_ids: np.ndarray,
    track_pos_m: np.ndarray,
    *,
    confirmed: np.ndarray | None = None,
    center_m: Sequence[float] = (3000.0, 3000.0),
) -> int | None:
    """The id of the track ``ref`` designates among this tick's tracks, or None if none fits.

    ``TrackId`` must be present (confirmed or not); the other designations consider confirmed
    tracks only. The supervision layer should keep the designation and resolve it again each tick
    while it yields None or its track is gone, so that a script stays right when tracks appear
    late or are re-initiated under a new id.
    """
    ids = np.asarray(track_ids, dtype=np.int64).reshape(-1)
    if isinstance(ref, TrackId):
        return ref.id if (ids == ref.id).any() else None
    pos = np.asarray(track_pos_m, dtype=float).reshape(-1, 2)
    ok = np.ones(ids.shape[0], dtype=bool) if confirmed is None else np.asarray(confirmed, dtype=bool).reshape(-1)
    if isinstance(ref, NearestTrack):
        d = np.hypot(pos[:, 0] - ref.x_m, pos[:, 1] - ref.y_m)
    else:
        rel = pos - np.asarray(center_m, dtype=float)
        bearing = np.degrees(np.arctan2(rel[:, 1], rel[:, 0]))
        off = np.abs((bearing - ref.bearing_deg + 180.0) % 360.0 - 180.0)
        ok = ok & (off <= ref.tol_deg)
        d = np.hypot(rel[:, 0], rel[:, 1])
    if not ok.any():
        return None
    d = np.where(ok, d, np.inf)
    return int(ids[int(np.argmin(d))])


# -- commands ------------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class Command:
    """A parsed command. ``text`` is the line as typed; ``drone`` the sysid, None for global ones."""

    kind: ClassVar[str] = ""
    text: str = field(default="", compare=False)
    drone: int | None = None

    @property
    def index(self) -> int | None:
        """The drone's row in the allies' arrays (sysid - 1), None for a global command."""
        return None if self.drone is None else self.drone - 1


@dataclass(frozen=True, kw_only=True)
class Status(Command):
    kind: ClassVar[str] = "status"


@dataclass(frozen=True, kw_only=True)
class Tracks(Command):
    kind: ClassVar[str] = "tracks"


@dataclass(frozen=True, kw_only=True)
class Takeover(Command):
    """The operator flies drone D (it holds position until told otherwise)."""

    kind: ClassVar[str] = "takeover"
    drone: int


@dataclass(frozen=True, kw_only=True)
class Release(Command):
    """Give drone D back to the expert / AI."""

    kind: ClassVar[str] = "release"
    drone: int


@dataclass(frozen=True, kw_only=True)
class Vel(Command):
    """Fly drone D at ``speed_ratio`` of its top speed along ``angle_deg`` (takes it over)."""

    kind: ClassVar[str] = "vel"
    drone: int
    speed_ratio: float
    angle_deg: float

    @property
    def angle_rad(self) -> float:
        """The moving angle in [-pi, pi], as the world's ``move_angle_rad``."""
        return math.remainder(math.radians(self.angle_deg), 2 * math.pi)


@dataclass(frozen=True, kw_only=True)
class Goto(Command):
    """Fly drone D to the point (x_m, y_m) and hold there (takes it over)."""

    kind: ClassVar[str] = "goto"
    drone: int
    x_m: float
    y_m: float


@dataclass(frozen=True, kw_only=True)
class Assign(Command):
    """Make ``target`` drone D's target, overriding the tactics layer until ``unassign``/``release``."""

    kind: ClassVar[str] = "assign"
    drone: int
    target: TrackRef


@dataclass(frozen=True, kw_only=True)
class Unassign(Command):
    """Give drone D's target choice back to the tactics layer."""

    kind: ClassVar[str] = "unassign"
    drone: int


@dataclass(frozen=True, kw_only=True)
class Fire(Command):
    """Fire one effector of drone D this tick."""

    kind: ClassVar[str] = "fire"
    drone: int
    effector: str  # emp | jam | spoof | hack


@dataclass(frozen=True, kw_only=True)
class Reward(Command):
    """Reward advice r_H for drone D's current behaviour: +1 or -1."""

    kind: ClassVar[str] = "reward"
    drone: int
    value: int


@dataclass(frozen=True, kw_only=True)
class Pause(Command):
    kind: ClassVar[str] = "pause"


@dataclass(frozen=True, kw_only=True)
class Resume(Command):
    kind: ClassVar[str] = "resume"


@dataclass(frozen=True, kw_only=True)
class Demo(Command):
    """Start or stop recording a demonstration."""

    kind: ClassVar[str] = "demo"
    action: str  # start | stop


@dataclass(frozen=True, kw_only=True)
class Help(Command):
    kind: ClassVar[str] = "help"
    topic: str | None = None


@dataclass(frozen=True, kw_only=True)
class Quit(Command):
    kind: ClassVar[str] = "quit"


TRACK_USAGE = "TRACK is an id (7 or T7, as tracks prints it), 'nearest X Y' or 'bearing DEG [TOL]'"
USAGE: dict[str, str] = {
    "status": "status  — the drones: position, controller, target",
    "tracks": "tracks  — the tracks: id, position, range and bearing from the area, payload",
    "takeover": "takeover D  — the operator flies drone D (D is the sysid, 1..N, or D1 as status prints it)",
    "release": "release D  — give drone D back to the expert / AI",
    "vel": "vel D SPEED_RATIO ANGLE_DEG  — speed ratio in [0, 1], angle in degrees CCW from east",
    "goto": "goto D X Y  — fly drone D to the point (X, Y) metres and hold",
    "assign": f"assign D TRACK  — target TRACK with drone D; {TRACK_USAGE}",
    "unassign": "unassign D  — the tactics layer picks drone D's target again",
    "fire": "fire D emp|jam|spoof|hack  — fire one effector of drone D",
    "reward": "reward D +1|-1  — reward advice for drone D",
    "pause": "pause  — stop the clock",
    "resume": "resume  — restart the clock",
    "demo": "demo start|stop  — record a demonstration",
    "help": "help [COMMAND]  — this list, or one command's usage",
    "quit": "quit  — end the session",
}
SUMMARY = "commands: " + ", ".join(USAGE) + " (help COMMAND for one)"


def help_text(topic: str | None = None) -> str:
    """The usage of one command, or every command's, one per line."""
    if topic is None:
        return "\n".join(USAGE.values())
    if topic not in USAGE:
        raise CommandError(f"no command {topic!r}; {SUMMARY}")
    return USAGE[topic]


def _bad(verb: str, why: str) -> CommandError:
    return CommandError(f"{why}; usage: {USAGE[verb]}")


def _number(text: str, verb: str, what: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise _bad(verb, f"{what} must be a number, got {text!r}") from None
    if not math.isfinite(x):
        raise _bad(verb, f"{what} must be finite, got {text!r}")
    return x


def _drones_are(n_drones: int) -> str:
    return "the only drone is 1" if n_drones == 1 else f"drones are 1..{n_drones}"


def _id(text: str, prefix: str) -> int:
    """An integer id, written bare (``7``) or as the printouts show it (``T7``, ``D2``, any case)."""
    if text[:1].lower() == prefix and len(text) > 1:
        text = text[1:]
    return int(text)


def _drone(text: str, verb: str, n_drones: int | None) -> int:
    try:
        d = _id(text, "d")
    except ValueError:
        raise _bad(verb, f"D must be a drone's sysid (an integer, or D2 as status prints it), got {text!r}") from None
    if d < 1 or (n_drones is not None and d > n_drones):
        span = _drones_are(n_drones) if n_drones is not None else "drones are 1 or more"
        raise _bad(verb, f"no drone {d} ({span})")
    return d


def _track(args: list[str], verb: str) -> TrackRef:
    if not args:
        raise _bad(verb, "missing TRACK")
    head, rest = args[0].lower(), args[1:]
    if head == "nearest":
        if len(rest) != 2:
            raise _bad(verb, "'nearest' takes X Y")
        return NearestTrack(x_m=_number(rest[0], verb, "X"), y_m=_number(rest[1], verb, "Y"))
    if head == "bearing":
        if len(rest) not in (1, 2):
            raise _bad(verb, "'bearing' takes DEG [TOL]")
        tol = _number(rest[1], verb, "TOL") if len(rest) == 2 else DEFAULT_BEARING_TOL_DEG
        if not 0.0 < tol <= 180.0:
            raise _bad(verb, f"TOL must be in (0, 180] degrees, got {tol:g}")
        return BearingTrack(bearing_deg=_number(rest[0], verb, "DEG"), tol_deg=tol)
    if rest:
        raise _bad(verb, f"unexpected {' '.join(rest)!r}")
    try:
        tid = _id(head, "t")
    except ValueError:
        raise _bad(verb, f"TRACK must be an id (7 or T7), 'nearest X Y' or 'bearing DEG', got {args[0]!r}") from None
    if tid < 0:
        raise _bad(verb, f"track ids are not negative, got {tid}")
    return TrackId(id=tid)


_ARITY = {"status": 0, "tracks": 0, "pause": 0, "resume": 0, "quit": 0, "takeover": 1, "release": 1,
          "unassign": 1, "vel": 3, "goto": 3, "fire": 2, "reward": 2, "demo": 1}
_ALIASES = {"exit": "quit", "q": "quit", "?": "help", "h": "help"}


def parse_command(line: str, n_drones: int | None = None) -> Command | None:
    """Parse one line; None for a blank line or a comment (``#``). Raises ``CommandError``.

    ``n_drones``: when given, a drone sysid above it is an error (no such drone).
    """
    text = line.split("#", 1)[0].strip()
    if not text:
        return None
    try:
        words = shlex.split(text)
    except ValueError as exc:
        raise CommandError(f"cannot read {text!r} ({exc}); {SUMMARY}") from None
    verb, args = words[0].lower(), words[1:]
    verb = _ALIASES.get(verb, verb)
    if verb not in USAGE:
        raise CommandError(f"unknown command {words[0]!r}; {SUMMARY}")
    if verb == "help":
        if len(args) > 1:
            raise _bad(verb, "too many arguments")
        topic = _ALIASES.get(args[0].lower(), args[0].lower()) if args else None
        if topic is not None and topic not in USAGE:
            raise CommandError(f"no command {args[0]!r}; {SUMMARY}")
        return Help(text=text, topic=topic)
    if verb == "assign":
        if len(args) < 2:
            raise _bad(verb, "expected D TRACK")
        return Assign(text=text, drone=_drone(args[0], verb, n_drones), target=_track(args[1:], verb))
    want = _ARITY[verb]
    if len(args) != want:
        raise _bad(verb, f"expected {plural(want, 'argument')}, got {len(args)}")
    if verb == "status":
        return Status(text=text)
    if verb == "tracks":
        return Tracks(text=text)
    if verb == "pause":
        return Pause(text=text)
    if verb == "resume":
        return Resume(text=text)
    if verb == "quit":
        return Quit(text=text)
    if verb == "demo":
        action = args[0].lower()
        if action not in ("start", "stop"):
            raise _bad(verb, f"expected start or stop, got {args[0]!r}")
        return Demo(text=text, action=action)
    d = _drone(args[0], verb, n_drones)
    if verb == "takeover":
        return Takeover(text=text, drone=d)
    if verb == "release":
        return Release(text=text, drone=d)
    if verb == "unassign":
        return Unassign(text=text, drone=d)
    if verb == "vel":
        sr = _number(args[1], verb, "SPEED_RATIO")
        if not 0.0 <= sr <= 1.0:
            raise _bad(verb, f"SPEED_RATIO must be in [0, 1], got {sr:g}")
        angle = _number(args[2], verb, "ANGLE_DEG")
        if not -360.0 <= angle <= 360.0:
            raise _bad(verb, f"ANGLE_DEG must be in [-360, 360] degrees, got {angle:g}")
        return Vel(text=text, drone=d, speed_ratio=sr, angle_deg=angle)
    if verb == "goto":
        return Goto(text=text, drone=d, x_m=_number(args[1], verb, "X"), y_m=_number(args[2], verb, "Y"))
    if verb == "fire":
        eff = args[1].lower()
        if eff not in EFFECTORS:
            raise _bad(verb, f"no effector {args[1]!r}")
        return Fire(text=text, drone=d, effector=eff)
    # reward
    if args[1] not in ("+1", "1", "-1"):
        raise _bad(verb, f"the reward is +1 or -1, got {args[1]!r}")
    return Reward(text=text, drone=d, value=-1 if args[1] == "-1" else 1)


# -- standing orders -----------------------------------------------------------------------


NO_TRACK = -1
_FREE, _HOLD, _VEL, _GOTO = 0, 1, 2, 3


class StandingOrders:
    """What the operator's commands leave standing, re-evaluated every tick on plain arrays.

    ``apply`` takes the commands of ``poll``; each tick ``targets`` gives the track id each
    drone's designation resolves to (a resolved id is kept while its track lives, resolved again
    when it is gone, -1 while nothing fits) and ``motion`` the operator's speed ratio and moving
    angle where the operator flies the drone. The caller hands both to the supervision layer
    (``Supervisor.assign`` / ``move`` / ``release``). Semantics:

    - ``takeover D``: the operator flies D; it holds its position (speed 0) until told otherwise;
    - ``vel D SR ANG``: the operator flies D at that speed ratio and angle;
    - ``goto D X Y``: the operator flies D straight to (X, Y) at full speed, then holds there;
    - ``assign D TRACK``: D's target is TRACK; the flight goes back to the drone layer (it ends a
      takeover, ``vel`` or ``goto`` of D); ``unassign D`` gives the target back to the tactics;
    - ``release D``: the operator lets go of D entirely (target and flight).

    Other commands (fire, reward, pause, demo, ...) are one-shot: the live loop acts on them.
    """

    def __init__(self, n_drones: int) -> None:
        self.n = int(n_drones)
        self.designation: list[TrackRef | None] = [None] * self.n
        self.locked = np.full(self.n, NO_TRACK, dtype=np.int64)
        self.mode = np.full(self.n, _FREE, dtype=np.int8)
        self.vel = np.zeros((self.n, 2))  # (speed ratio, angle rad) for vel
        self.goal_m = np.zeros((self.n, 2))  # goto point, or the hold point

    def apply(self, cmd: Command, ally_pos_m: np.ndarray) -> bool:
        """Record a standing command; False for a one-shot command (nothing recorded here)."""
        i = cmd.index
        if i is None or not 0 <= i < self.n:
            return False
        if isinstance(cmd, Takeover):
            self.mode[i] = _HOLD
            self.goal_m[i] = np.asarray(ally_pos_m, dtype=float).reshape(-1, 2)[i]
        elif isinstance(cmd, Vel):
            self.mode[i] = _VEL
            self.vel[i] = (cmd.speed_ratio, cmd.angle_rad)
        elif isinstance(cmd, Goto):
            self.mode[i] = _GOTO
            self.goal_m[i] = (cmd.x_m, cmd.y_m)
        elif isinstance(cmd, Assign):
            self.designation[i] = cmd.target
            self.locked[i] = NO_TRACK
            self.mode[i] = _FREE
        elif isinstance(cmd, Unassign):
            self.designation[i] = None
            self.locked[i] = NO_TRACK
        elif isinstance(cmd, Release):
            self.designation[i] = None
            self.locked[i] = NO_TRACK
            self.mode[i] = _FREE
        else:
            return False
        return True

    def in_force(self) -> list[str]:
        """The standing orders, one short text per drone that has one: ``D3 vel``, ``D1 -> T2``."""
        out = []
        for i in range(self.n):
            parts = []
            if self.mode[i] != _FREE:
                parts.append({_HOLD: "hold", _VEL: "vel", _GOTO: "goto"}[int(self.mode[i])])
            if self.designation[i] is not None:
                parts.append(f"-> T{self.locked[i]}" if self.locked[i] != NO_TRACK else "-> (target)")
            if parts:
                out.append(f"D{i + 1} " + " ".join(parts))
        return out

    @property
    def flown(self) -> np.ndarray:
        """(N,) bool: the operator flies these drones (takeover, vel, goto)."""
        return self.mode != _FREE

    @property
    def designated(self) -> np.ndarray:
        """(N,) bool: the operator chose these drones' target."""
        return np.array([d is not None for d in self.designation], dtype=bool)

    def targets(
        self,
        track_ids: np.ndarray,
        track_pos_m: np.ndarray,
        *,
        confirmed: np.ndarray | None = None,
        center_m: Sequence[float] = (3000.0, 3000.0),
    ) -> np.ndarray:
        """(N,) the track id each designation points at this tick, -1 where none (or none fits)."""
        ids = np.asarray(track_ids, dtype=np.int64).reshape(-1)
        alive = np.isin(self.locked, ids) & (self.locked != NO_TRACK)
        for i in np.flatnonzero(~alive & self.designated):  # only the drones whose track is gone
            tid = resolve_track(self.designation[i], ids, track_pos_m, confirmed=confirmed, center_m=center_m)
            self.locked[i] = NO_TRACK if tid is None else tid
        out = self.locked.copy()
        out[~self.designated] = NO_TRACK
        return out

    def motion(self, ally_pos_m: np.ndarray, v_max_m_s: float, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
        """(N, 2) operator (speed ratio, moving angle rad) and (N,) bool where the operator flies."""
        pos = np.asarray(ally_pos_m, dtype=float).reshape(-1, 2)
        out = np.zeros((self.n, 2))
        to = self.goal_m - pos
        dist = np.hypot(to[:, 0], to[:, 1])
        seek = (self.mode == _GOTO) | (self.mode == _HOLD)
        out[seek, 0] = np.minimum(1.0, dist[seek] / max(v_max_m_s * dt_s, 1e-9))
        out[seek, 1] = np.arctan2(to[seek, 1], to[seek, 0])
        vel = self.mode == _VEL
        out[vel] = self.vel[vel]
        return out, self.flown

    def to_supervisor(
        self,
        supervisor,
        track_ids: np.ndarray,
        track_pos_m: np.ndarray,
        ally_pos_m: np.ndarray,
        *,
        v_max_m_s: float,
        dt_s: float,
        confirmed: np.ndarray | None = None,
        center_m: Sequence[float] = (3000.0, 3000.0),
    ) -> None:
        """Write this tick's operator orders into a ``policies.supervision.Supervisor``.

        The standing orders own the supervisor's operator orders: every drone's target and
        motion order is set from them (none where the operator gave none), in arrays.
        """
        if supervisor.orders.target_id.shape[0] != self.n:
            supervisor.resize(self.n)
        o = supervisor.orders
        o.target_id[:] = self.targets(track_ids, track_pos_m, confirmed=confirmed, center_m=center_m)
        o.assign_until_t_s[:] = np.inf
        motion, flown = self.motion(ally_pos_m, v_max_m_s, dt_s)
        o.motion[flown] = motion[flown]
        o.motion_on[:] = flown
        o.motion_until_t_s[:] = np.inf


# -- sources -------------------------------------------------------------------------------


class CommandSource(Protocol):
    """Where commands come from. ``poll`` returns the commands due at this tick and never blocks."""

    def poll(self, tick: int, t_s: float) -> list[Command]:
        ...

    def set_drones(self, n_drones: int) -> None:
        ...

    def close(self) -> None:
        ...


@dataclass(frozen=True, kw_only=True)
class ScriptLine:
    """One command of a script with its trigger: a tick, or a simulated time in seconds."""

    tick: int | None
    t_s: float | None
    command: Command
    where: str  # FILE:LINE, for error messages

    def due(self, tick: int, t_s: float) -> bool:
        return (self.tick is not None and tick >= self.tick) or (self.t_s is not None and t_s >= self.t_s)


_STAMP = re.compile(r"^@(?:(?P<tick>\d+)|[tT]=(?P<sec>\d+(?:\.\d*)?|\.\d+)s)$")


class ScriptSource:
    """A script: each line ``@TICK command``, ``@T=SECONDSs command`` or ``command``.

    A line without a stamp runs with the previous line's stamp (the first ones at once). ``#``
    starts a comment. Every line is parsed on load, so a bad script fails before the trial starts.
    """

    def __init__(self, text: str, name: str = "<script>", n_drones: int | None = None) -> None:
        self.name = name
        self.lines: list[ScriptLine] = []
        tick: int | None = 0
        t_s: float | None = None
        for no, raw in enumerate(text.splitlines(), start=1):
            where = f"{name}:{no}"
            body = raw.split("#", 1)[0].strip()
            if not body:
                continue
            if body.startswith("@"):
                stamp, _, body = body.partition(" ")
                m = _STAMP.match(stamp)
                if m is None:
                    raise UserError(f"{where}: bad stamp {stamp!r} (use @TICK or @T=SECONDSs)")
                if m["tick"] is not None:
                    tick, t_s = int(m["tick"]), None
                else:
                    tick, t_s = None, float(m["sec"])
                body = body.strip()
                if not body:
                    raise UserError(f"{where}: a stamp without a command")
            try:
                cmd = parse_command(body, n_drones)
            except CommandError as exc:
                raise UserError(f"{where}: {exc}") from None
            assert cmd is not None
            self.lines.append(ScriptLine(tick=tick, t_s=t_s, command=cmd, where=where))
        self._next = 0

    @classmethod
    def load(cls, name_or_path: str | Path, n_drones: int | None = None) -> "ScriptSource":
        """A script file, or the name of one shipped in ``policies/scripts/NAME.cuas``."""
        path = Path(name_or_path)
        if path.is_file():
            try:
                return cls(path.read_text(), str(path), n_drones)
            except (OSError, UnicodeDecodeError) as exc:
                raise UserError(f"{path}: cannot read the script ({exc})") from None
        shipped = shipped_scripts()
        name = str(name_or_path)
        if name in shipped:
            res = resources.files("policies").joinpath("scripts", f"{name}.cuas")
            return cls(res.read_text(), f"{name}.cuas", n_drones)
        raise UserError(f"no script {name!r}: not a file, nor a shipped script ({', '.join(shipped) or 'none'})")

    def set_drones(self, n_drones: int) -> None:
        """Once the number of allies is known: every drone the script names must exist (UserError)."""
        self.check_drones(n_drones)

    def check_drones(self, n_drones: int) -> None:
        """Once the number of allies is known: every drone the script names must exist."""
        for line in self.lines:
            d = line.command.drone
            if d is not None and d > n_drones:
                has = "drone 1 only" if n_drones == 1 else f"drones 1..{n_drones}"
                raise UserError(f"{line.where}: no drone {d} (this trial has {has})")

    def poll(self, tick: int, t_s: float) -> list[Command]:
        """The commands due by now that were not returned yet, in file order.

        Lines are consumed in order: a line waits for the ones before it, so a script reads top
        to bottom as a timeline even if the stamps mix ticks and seconds.
        """
        out = []
        while self._next < len(self.lines) and self.lines[self._next].due(tick, t_s):
            out.append(self.lines[self._next].command)
            self._next += 1
        return out

    @property
    def finished(self) -> bool:
        return self._next >= len(self.lines)

    def close(self) -> None:
        pass


def shipped_scripts() -> list[str]:
    """The names of the operator scripts shipped in the package."""
    try:
        folder = resources.files("policies").joinpath("scripts")
        return sorted(p.name[: -len(".cuas")] for p in folder.iterdir() if p.name.endswith(".cuas"))
    except (FileNotFoundError, NotADirectoryError):
        return []
