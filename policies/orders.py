"""The operator's order language: commands parsed into typed values, and the protocol of their sources.

This module only parses. Applying a command (an operator outranks the expert and the AI for a
drone until ``release``) is the supervision layer's job; it drains a ``CommandSource`` once per
tick with ``poll(tick, t_s)``, which never blocks.

Drones are named by their sysid ``D`` (1..N, the ally with index D - 1), as a number or as
``status`` prints it (``D2``). Angles are in degrees, counter-clockwise from +x (east), like the
world's ``move_angle_rad``. A track is designated by its id (``7`` or ``T7``), ``nearest X Y`` or
``bearing DEG [TOL]`` (``policies.designations``).

Sources: ``ScriptSource`` (``--script NAME|FILE``) is in ``policies.script_source``; the console's
``LineSource`` (typed or piped lines) and ``Sources`` (several at once) are in ``gcs.console``.
``policies.standing_orders.StandingOrders`` keeps what the commands leave standing (designations,
takeover, vel, goto) and re-evaluates it each tick for the supervision layer. See ``docs/gcs.md``.
"""

from __future__ import annotations

import dataclasses
import math
import shlex
from dataclasses import dataclass, field
from typing import ClassVar, Protocol

from policies.designations import DEFAULT_BEARING_TOL_DEG, BearingTrack, NearestTrack, TrackId, TrackRef

EFFECTORS = ("emp", "jam", "spoof", "hack")
PAYLOAD_NAMES = {-1: "?", 0: "safe", 1: "unknown", 2: "moderate", 3: "dangerous"}


class CommandError(ValueError):
    """A line that is not a valid command; the message is one line of help."""


def plural(n: int, noun: str, nouns: str | None = None) -> str:
    """``n`` and the noun in the number it takes: ``1 track``, ``2 tracks``, ``1 enemy``, ``0 enemies``.

    ``nouns``: the plural when it is not ``noun + "s"``.
    """
    return f"{n} {noun if n == 1 else (nouns if nouns is not None else noun + 's')}"


# -- commands ------------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class Command:
    """A parsed command. ``text`` is the line as typed; ``drone`` the sysid, None for global ones."""

    kind: ClassVar[str] = ""
    text: str = field(default="", compare=False)
    drone: int | None = None
    all_drones: bool = False  # ``D`` was ``all`` (``ALL_VERBS``): the loop applies it to every drone

    @property
    def index(self) -> int | None:
        """The drone's row in the allies' arrays (sysid - 1), None for a global command (or ``all``)."""
        return None if self.drone is None or self.all_drones else self.drone - 1

    def for_drone(self, drone: int) -> Command:
        """This command for one drone (of an ``all``)."""
        return dataclasses.replace(self, drone=drone, all_drones=False)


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
class Intercept(Command):
    """Fly drone D straight at its target at top speed once the target is within ``range_m``
    (takes it over while it is; the drone layer flies it farther out). The target is D's
    assignment: the tactics layer's, or the operator's ``assign``."""

    kind: ClassVar[str] = "intercept"
    drone: int
    range_m: float = math.inf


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
    """Reward advice r_H for drone D's current behaviour: +1 or -1; ``approach``: a standing
    judgement, +1 every tick D closes on its target and -1 every tick it opens, until ``release D``."""

    kind: ClassVar[str] = "reward"
    drone: int
    value: int  # +1 | -1; 0 with ``approach``
    approach: bool = False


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
    "takeover": "takeover D  — the operator flies drone D (D is the sysid, 1..N, or D1 as status prints it; all: every drone)",
    "release": "release D  — give drone D back to the expert / AI",
    "vel": "vel D SPEED_RATIO ANGLE_DEG  — speed ratio in [0, 1], angle in degrees CCW from east",
    "goto": "goto D X Y  — fly drone D to the point (X, Y) metres and hold",
    "intercept": "intercept D [RANGE_M]  — fly drone D straight at its target once it is within RANGE_M (default: now)",
    "assign": f"assign D TRACK  — target TRACK with drone D; {TRACK_USAGE}",
    "unassign": "unassign D  — the tactics layer picks drone D's target again",
    "fire": "fire D emp|jam|spoof|hack  — fire one effector of drone D",
    "reward": "reward D +1|-1|approach  — reward advice for drone D (approach: +1/-1 each tick it closes/opens)",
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


_ARITY = {
    "status": 0,
    "tracks": 0,
    "pause": 0,
    "resume": 0,
    "quit": 0,
    "takeover": 1,
    "release": 1,
    "unassign": 1,
    "vel": 3,
    "goto": 3,
    "intercept": (1, 2),
    "fire": 2,
    "reward": 2,
    "demo": 1,
}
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
    if isinstance(want, tuple):
        if not want[0] <= len(args) <= want[1]:
            raise _bad(verb, f"expected {want[0]} or {want[1]} arguments, got {len(args)}")
    elif len(args) != want:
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
    every = args[0].lower() == "all" and verb in ALL_VERBS
    d = 0 if every else _drone(args[0], verb, n_drones)
    cmd = _per_drone(verb, text, d, args)
    return dataclasses.replace(cmd, all_drones=True) if every else cmd


ALL_VERBS = ("takeover", "release", "intercept", "reward")
"""The commands whose D may be ``all`` (every drone of the trial)."""


def _per_drone(verb: str, text: str, d: int, args: list[str]) -> Command:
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
    if verb == "intercept":
        r = _number(args[1], verb, "RANGE_M") if len(args) == 2 else math.inf
        if not r > 0:
            raise _bad(verb, f"RANGE_M must be positive, got {r:g}")
        return Intercept(text=text, drone=d, range_m=r)
    if verb == "fire":
        eff = args[1].lower()
        if eff not in EFFECTORS:
            raise _bad(verb, f"no effector {args[1]!r}")
        return Fire(text=text, drone=d, effector=eff)
    # reward
    if args[1].lower() == "approach":
        return Reward(text=text, drone=d, value=0, approach=True)
    if args[1] not in ("+1", "1", "-1"):
        raise _bad(verb, f"the reward is +1, -1 or approach, got {args[1]!r}")
    return Reward(text=text, drone=d, value=-1 if args[1] == "-1" else 1)


# -- sources -------------------------------------------------------------------------------


class CommandSource(Protocol):
    """Where commands come from. ``poll`` returns the commands due at this tick and never blocks."""

    def poll(self, tick: int, t_s: float) -> list[Command]: ...

    def set_drones(self, n_drones: int) -> None: ...

    def close(self) -> None: ...
