"""Operator scripts: ``ScriptSource`` (``--script NAME|FILE``), lines ``@TICK command`` or ``@T=SECONDSs command``.

A script is a source of commands (``policies.orders.CommandSource``): every line is parsed on
load, and ``poll`` hands out the commands due by the tick. Scripts shipped with the package are
in ``policies/scripts/NAME.cuas`` (``shipped_scripts``).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from policies.orders import Command, CommandError, parse_command
from sim_vehicles.errors import UserError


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
    def load(cls, name_or_path: str | Path, n_drones: int | None = None) -> ScriptSource:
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
