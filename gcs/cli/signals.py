"""SIGTERM and SIGHUP taken down Ctrl-C's path, for the commands that must stop cleanly.

Within ``sigterm_as_interrupt()`` the signal raises ``Terminated`` (a ``KeyboardInterrupt``) in the
main thread, so every ``finally`` on the way out (the trial record, the swarm, the link, the
viewer) runs as for Ctrl-C; the command then exits 128 + the signal (143 for SIGTERM).
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator


class Terminated(KeyboardInterrupt):
    """SIGTERM (or SIGHUP), raised in the main thread: a KeyboardInterrupt, so every ``except
    KeyboardInterrupt`` and ``finally`` on the way out (the trial record, the swarm, the link, the
    viewer) runs as for Ctrl-C; ``run`` turns it into exit code 128 + the signal (143 for SIGTERM)."""

    def __init__(self, signum: int = int(signal.SIGTERM)) -> None:
        super().__init__(signum)
        self.signum = int(signum)

    @property
    def exit_code(self) -> int:
        return 128 + self.signum

    @property
    def name(self) -> str:
        return signal.Signals(self.signum).name


_term_depth = 0  # nesting of sigterm_as_interrupt(): the outermost one owns the handlers
_term_fired = False


@contextlib.contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """Within: SIGTERM and SIGHUP (unless ignored, as under nohup) raise ``Terminated`` in the main
    thread, once: a second is ignored while the first unwinds. Out of the main thread it does
    nothing (Python runs signal handlers in the main thread only)."""
    global _term_depth, _term_fired
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def on_term(signum, frame) -> None:
        global _term_fired
        if _term_fired:
            return
        _term_fired = True
        raise Terminated(signum)

    old: dict[int, object] = {}
    if _term_depth == 0:
        _term_fired = False
        for sig in (signal.SIGTERM, getattr(signal, "SIGHUP", None)):
            if sig is None:
                continue
            was = signal.getsignal(sig)
            if sig != signal.SIGTERM and was == signal.SIG_IGN:
                continue
            old[sig] = was
            signal.signal(sig, on_term)
    _term_depth += 1
    try:
        yield
    finally:
        _term_depth -= 1
        for sig, was in old.items():
            signal.signal(sig, was if was is not None else signal.SIG_DFL)
