"""What the station shows: its one-line live status on stderr (``StatusLine``; messages on lines
of their own), the status's and the viewer's texts, and the viewer's scene of a tick."""

from __future__ import annotations

import math
import sys
import time
from typing import TextIO

import numpy as np

from policies.stack import Decision
from policies.supervision import Source
from sim_vehicles.ticks import TickData

SOURCE_NAMES = {int(s): s.name.lower() for s in Source}


class StatusLine:
    """One line, rewritten in place on a terminal (4 Hz), a plain line every ``every_s`` otherwise."""

    def __init__(
        self,
        out: TextIO | None = None,
        *,
        every_s: float | None = None,
        enabled: bool = True,
        inplace: bool | None = None,
    ) -> None:
        self.out = sys.stderr if out is None else out
        self.tty = bool(getattr(self.out, "isatty", lambda: False)()) if inplace is None else inplace
        self.every_s = every_s if every_s is not None else (0.25 if self.tty else 5.0)
        self.enabled = enabled
        self._last = -math.inf
        self._width = 0

    def show(self, text: str, *, force: bool = False) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        if not force and now - self._last < self.every_s:
            return
        self._last = now
        try:
            if self.tty:
                pad = max(0, self._width - len(text))
                self.out.write("\r" + text + " " * pad)
                self._width = len(text)
            else:
                self.out.write(text + "\n")
            self.out.flush()
        except (OSError, ValueError):
            pass

    def say(self, text: str) -> None:
        """A message on a line of its own (the status line is redrawn after it); shown even when disabled."""
        try:
            if self.tty and self._width:
                self.out.write("\r" + " " * self._width + "\r")
                self._width = 0
            self.out.write(text + "\n")
            self.out.flush()
        except (OSError, ValueError):
            pass
        self._last = -math.inf

    def end(self) -> None:
        if self.enabled and self.tty and self._width:
            try:
                self.out.write("\n")
                self.out.flush()
            except (OSError, ValueError):
                pass
            self._width = 0


def controllers(decision: Decision | None, n: int) -> list[str]:
    """Who flies each drone this tick (operator, expert, ai), "-" before any decision."""
    if decision is None:
        return ["-"] * n
    src = np.maximum(decision.motion_source, decision.assign_source)
    return [SOURCE_NAMES.get(int(s), "-") for s in src]


def status_text(
    k: int, tick: TickData, decision: Decision | None, n_tracks: int, loop_ms: list[float], paused: bool, demo: bool
) -> str:
    """The live status line: tick, allies up, tracks, neutralized, the operator's drones, the loop."""
    a = tick.allies
    up = int((a.functional & a.link_up).sum())
    d = decision
    op = (
        ""
        if d is None
        else " ".join(
            f"D{i + 1}"
            for i in np.flatnonzero((d.motion_source == Source.OPERATOR) | (d.assign_source == Source.OPERATOR))
        )
    )
    lat = f" | loop {loop_ms[-1]:.1f} ms" if loop_ms else ""
    flags = (" PAUSED" if paused else "") + (" DEMO" if demo else "")
    return (
        f"tick {k} t={tick.t_s:.0f}s | allies {up}/{len(a)} | tracks {n_tracks} | "
        f"neutralized {tick.status.neutralized} | operator: {op or '-'}{lat}{flags}"
    )


def hud_text(tick: TickData, paused: bool, orders: list[str]) -> str:
    """The viewer's heads-up line: tick, outcome so far, neutralized, allies up, orders in force."""
    a = tick.allies
    st = tick.status
    return (
        f"tick {st.tick} | {st.outcome or 'running'}{' (paused)' if paused else ''} | "
        f"neutralized {st.neutralized} | allies up {int((a.functional & a.link_up).sum())}/{len(a)} | "
        f"operator: {', '.join(orders) if orders else '-'}"
    )


def viewer_scene(tick: TickData, full_tracks, decision: Decision | None, controller: list[str], hud: str):
    """The viewer's ``Scene`` of a tick: the allies from telemetry, the confirmed tracks with their
    covariances and payloads (``full_tracks``: the tracker's output), the assignments."""
    # deferred: meshcat only with --viz
    from gcs.viewer import Scene

    a = tick.allies
    ft = full_tracks
    conf = np.asarray(ft.confirmed, dtype=bool) if ft is not None and len(ft) else np.zeros(0, dtype=bool)
    return Scene(
        t_s=tick.t_s,
        ally_pos_m=a.pos_m,
        ally_heading_rad=a.heading_rad,
        ally_functional=a.functional & a.link_up,
        track_ids=ft.ids[conf] if conf.size else None,
        track_pos_m=ft.pos_m[conf] if conf.size else None,
        track_cov=ft.pos_cov_m2[conf] if conf.size else None,
        track_payload=np.asarray(ft.payload)[conf] if conf.size else None,
        assignments=decision.target_id if decision is not None else None,
        ally_ids=np.asarray(a.sysid),
        ally_controller=controller,
        hud=hud,
    )
