"""The operator console's front-end: commands typed or piped on a text stream, several sources at
once, and the text of ``status`` and ``tracks``.

The order language itself is ``policies.orders`` (parsing), with ``policies.designations`` (track
designations), ``policies.script_source`` (scripts) and ``policies.standing_orders`` (the standing
orders the supervision layer applies); this module reads lines into it and formats what the
operator sees. See ``docs/gcs.md``.
"""

from __future__ import annotations

import queue
import sys
import threading
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import TextIO

import numpy as np

from policies.orders import PAYLOAD_NAMES, Command, CommandError, CommandSource, Help, help_text, parse_command, plural
from policies.script_source import ScriptSource


class LineSource:
    """Commands typed or piped on a text stream, read by a daemon thread into a queue.

    A bad line prints one line of help on ``out`` and queues nothing; ``help`` is answered here
    too. With ``prompt`` (an interactive terminal) a prompt is shown before each line; ``input()``
    gives line editing when the stream is the terminal. End of input just stops the reader.
    """

    def __init__(
        self,
        stream: TextIO | None = None,
        *,
        n_drones: int | None = None,
        out: TextIO | None = None,
        prompt: str | None = None,
    ) -> None:
        self.stream = sys.stdin if stream is None else stream
        self.out = sys.stdout if out is None else out
        self.n_drones = n_drones
        self.prompt = prompt
        self._queue: queue.SimpleQueue[Command] = queue.SimpleQueue()
        self._stop = threading.Event()
        self.eof = threading.Event()
        self._thread = threading.Thread(target=self._read, name="cuas-console", daemon=True)
        self._thread.start()

    def _say(self, text: str) -> None:
        try:
            self.out.write(text + "\n")
            self.out.flush()
        except (OSError, ValueError):
            pass

    def _readline(self) -> str:
        if self.prompt is not None and self.stream is sys.stdin:
            try:
                return input(self.prompt) + "\n"
            except EOFError:
                return ""
        if self.prompt is not None:
            self.out.write(self.prompt)
            self.out.flush()
        return self.stream.readline()

    def _read(self) -> None:
        while not self._stop.is_set():
            try:
                line = self._readline()
            except (OSError, ValueError, KeyboardInterrupt):
                break
            if not line:
                break
            try:
                cmd = parse_command(line, self.n_drones)
            except CommandError as exc:
                self._say(f"? {exc}")
                continue
            if cmd is None:
                continue
            if isinstance(cmd, Help):
                self._say(help_text(cmd.topic))
                continue
            self._queue.put(cmd)
        self.eof.set()

    def set_drones(self, n_drones: int) -> None:
        """From now on a sysid above ``n_drones`` is refused with a line of help."""
        self.n_drones = int(n_drones)

    def poll(self, tick: int, t_s: float) -> list[Command]:
        out = []
        while True:
            try:
                out.append(self._queue.get_nowait())
            except queue.Empty:
                return out

    def close(self) -> None:
        """Stop reading (the thread is a daemon: a blocked read never holds the process)."""
        self._stop.set()


class Sources:
    """Several sources polled together, in the order given (a script, then the console)."""

    def __init__(self, sources: Iterable[CommandSource]) -> None:
        self.sources = list(sources)

    def poll(self, tick: int, t_s: float) -> list[Command]:
        return [c for s in self.sources for c in s.poll(tick, t_s)]

    def set_drones(self, n_drones: int) -> None:
        """Tell every source the number of allies of this trial (a script naming more is a UserError)."""
        for s in self.sources:
            getattr(s, "set_drones", lambda n: None)(n_drones)

    def close(self) -> None:
        for s in self.sources:
            s.close()


def open_sources(
    *,
    console: bool = False,
    script: str | Path | None = None,
    n_drones: int | None = None,
    stdin: TextIO | None = None,
    out: TextIO | None = None,
) -> Sources:
    """The sources ``cuas gcs``/``cuas run`` asked for: ``--script`` and/or ``--console``.

    With ``--console`` the stdin is read: with a prompt when it is a terminal, silently when piped.
    """
    found: list[CommandSource] = []
    if script is not None:
        found.append(ScriptSource.load(script, n_drones))
    if console:
        stream = sys.stdin if stdin is None else stdin
        tty = bool(getattr(stream, "isatty", lambda: False)())
        found.append(LineSource(stream, n_drones=n_drones, out=out, prompt="cuas> " if tty else None))
    return Sources(found)


# -- what status and tracks print ----------------------------------------------------------


def format_status(
    tick: int,
    t_s: float,
    pos_m: np.ndarray,
    functional: np.ndarray,
    *,
    controller: Sequence[str] | None = None,
    target: np.ndarray | None = None,
    link_up: np.ndarray | None = None,
    paused: bool = False,
    demo: bool = False,
    outcome: str | None = None,
) -> str:
    """One header line, then one line per drone: sysid, position, state, controller, target.

    ``controller[i]``: who commands drone i (operator | expert | ai); ``target[i]``: its track id
    or -1. Plain arrays, indexed like the allies.
    """
    pos = np.asarray(pos_m, dtype=float).reshape(-1, 2)
    n = pos.shape[0]
    ok = np.asarray(functional, dtype=bool)
    up = np.ones(n, dtype=bool) if link_up is None else np.asarray(link_up, dtype=bool)
    flags = [f for f, on in (("PAUSED", paused), ("DEMO", demo)) if on]
    head = f"tick {tick}  t={t_s:.1f}s  {plural(n, 'drone')}, {int(ok.sum())} up"
    if outcome:
        head += f"  outcome {outcome}"
    if flags:
        head += "  " + " ".join(flags)
    lines = [head]
    for i in range(n):
        state = "ok" if ok[i] and up[i] else ("down" if not ok[i] else "no-link")
        who = controller[i] if controller is not None else "-"
        tgt = "-" if target is None or int(target[i]) < 0 else f"track {int(target[i])}"
        lines.append(f"  D{i + 1:<3} ({pos[i, 0]:7.0f}, {pos[i, 1]:7.0f})  {state:<7} {who:<8} {tgt}")
    return "\n".join(lines)


def format_tracks(
    track_ids: np.ndarray,
    pos_m: np.ndarray,
    *,
    vel_m_s: np.ndarray | None = None,
    payload: np.ndarray | None = None,
    confirmed: np.ndarray | None = None,
    center_m: Sequence[float] = (3000.0, 3000.0),
) -> str:
    """One line per track: id, position, range and bearing (degrees CCW from east) from the area."""
    ids = np.asarray(track_ids, dtype=np.int64).reshape(-1)
    if ids.size == 0:
        return "no tracks"
    pos = np.asarray(pos_m, dtype=float).reshape(-1, 2)
    rel = pos - np.asarray(center_m, dtype=float)
    rng = np.hypot(rel[:, 0], rel[:, 1])
    brg = np.degrees(np.arctan2(rel[:, 1], rel[:, 0]))
    order = np.argsort(rng, kind="stable")
    lines = [f"{plural(int(ids.size), 'track')} (range and bearing from the area's centre)"]
    for k in order:
        conf = "" if confirmed is None else (" confirmed" if bool(confirmed[k]) else " tentative")
        spd = "" if vel_m_s is None else f"  {float(np.hypot(*np.asarray(vel_m_s)[k])):4.1f} m/s"
        pl = "" if payload is None else f"  {PAYLOAD_NAMES.get(int(payload[k]), '?')}"
        lines.append(
            f"  T{int(ids[k]):<4} ({pos[k, 0]:7.0f}, {pos[k, 1]:7.0f})  {rng[k]:6.0f} m  "
            f"{brg[k]:5.0f} deg{spd}{pl}{conf}"
        )
    return "\n".join(lines)
