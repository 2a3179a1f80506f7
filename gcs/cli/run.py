"""``cuas run``: the main job. The swarm (a ``cuas swarm`` subprocess) and the ground station (this
process) over MAVLink/UDP on loopback, one trial (or ``--episodes N``) to the end.

Lockstep as fast as possible, unless ``--console`` or ``--viz`` (or ``--speedup``) ask for real
time. Prints a live one-line status and the outcome; writes the trial record, the blue link's
tlog and the trajectory plot, and says where they are.

Ending it: Ctrl-C (SIGINT), SIGTERM and SIGHUP take the same clean path (the trial in play is
recorded as ``aborted``; the swarm and the ``--viz`` viewer's server are stopped): Ctrl-C exits
130, SIGTERM 143 and SIGHUP 129 (128 + the signal, what a shell reports for a process the signal
killed). A second SIGTERM while it stops is ignored (the stopping takes at most ~10 s). Killed
outright (SIGKILL), it cannot stop them itself: on Linux the swarm and the viewer's server are
then sent SIGTERM by the kernel when this process dies (``PR_SET_PDEATHSIG``), and the viewer's
server also ends at EOF on its stdin.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Iterator

from gcs.cli.gcs import add_station_arguments, check_args, make_station, play, positive_seconds, result_json, signing_key
from sim_vehicles.config import UserError


EXIT_TERMINATED = 128 + int(signal.SIGTERM)  # 143
EPILOG = ("Exit status: 0 done; 2 bad input; 130 Ctrl-C; 143 SIGTERM (129 SIGHUP). Ctrl-C, SIGTERM and SIGHUP "
          "end it the same clean way: the trial in play is recorded as aborted, the swarm and the viewer are stopped.")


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


# run in the child before the real command: SIGTERM to it when its parent dies (Linux), even by SIGKILL;
# the parent gone already (it died between fork and prctl): exit at once. Kept across exec.
_DIE_WITH_PARENT = (
    "import ctypes, os, signal, sys\n"
    "ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGTERM), 0, 0, 0)\n"  # 1: PR_SET_PDEATHSIG
    "sys.exit(1) if os.getppid() != int(sys.argv[1]) else os.execv(sys.argv[2], sys.argv[2:])\n"
)


def dies_with_parent(cmd: list[str]) -> list[str]:
    """``cmd`` run so that it gets SIGTERM when this process dies (Linux, started from the main thread:
    the kernel signals when the *thread* that started it ends); elsewhere ``cmd`` unchanged."""
    if not sys.platform.startswith("linux") or threading.current_thread() is not threading.main_thread():
        return cmd
    return [sys.executable, "-c", _DIE_WITH_PARENT, str(os.getpid()), *cmd]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.epilog = EPILOG
    add_station_arguments(p)
    p.add_argument("--speedup", type=float, default=None, metavar="X",
                   help="real time at X times the world's clock (default: lockstep, or 1 with --console/--viz)")
    p.add_argument("--connect-timeout", type=positive_seconds, default=60.0, metavar="S",
                   help="how long to wait for the swarm to start (default 60 s)")


class SwarmProcess:
    """``cuas swarm`` as a child process sending to the station's port; stopped on ``close``."""

    def __init__(self, scenario: str, seed: int, port: int, *, speedup: float | None, key_file: str | None,
                 log_dir: Path | None = None) -> None:
        cmd = [sys.executable, "-m", "gcs", "swarm", "--scenario", scenario, "--seed", str(seed),
               "--gcs", f"127.0.0.1:{port}"]
        cmd += ["--lockstep"] if speedup is None else ["--speedup", f"{speedup:g}"]
        if key_file:
            cmd += ["--signing-key", key_file]
        # its output goes to a temporary file, copied to LOG_DIR/swarm.log at close once a trial was
        # recorded there (a start that fails leaves no files behind)
        self.log = tempfile.TemporaryFile(mode="w+")
        self.log_dir = log_dir
        self.proc = subprocess.Popen(dies_with_parent(cmd), stdin=subprocess.DEVNULL, stdout=self.log,
                                     stderr=subprocess.STDOUT)

    def failed(self) -> str | None:
        """None while it runs; else why it stopped (its last line of output)."""
        if self.proc.poll() is None:
            return None
        self.log.flush()
        self.log.seek(0)
        lines = [ln.strip() for ln in self.log.read().splitlines() if ln.strip()]
        return f"exit {self.proc.returncode}" + (f": {lines[-1]}" if lines else "")

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(5.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5.0)
        try:
            if self.log_dir is not None and (self.log_dir / "trials.sqlite").exists():
                self.log.flush()
                self.log.seek(0)
                (self.log_dir / "swarm.log").write_text(self.log.read())
        except OSError:
            pass  # the swarm's log is a help, never a reason to lose the outcome
        self.log.close()


def wait_for_swarm(link, swarm: SwarmProcess, timeout_s: float) -> None:
    """Until the swarm's clock is heard; a swarm that dies first is a one-line error."""
    from gcs.protocol import codec

    deadline = time.monotonic() + timeout_s
    while True:
        v = link.vehicles.get(codec.CLOCK_SYSID)
        if v is not None and v.addr is not None:
            return
        why = swarm.failed()
        if why is not None:
            raise UserError(f"the swarm stopped before the trial started ({why})")
        if time.monotonic() >= deadline:
            raise UserError(f"the swarm did not start within {timeout_s:g} s")
        link.pump(0.1)


def run_with_swarm(args: argparse.Namespace, *, status: bool = True, report: bool = True) -> list:
    """Start the swarm, run the station's trials against it, stop the swarm; the ``TrialResult``s."""
    from gcs.link.mavlink import MavlinkLink
    from sim_vehicles.scenario import load_scenario

    check_args(args)
    if args.speedup is not None and not args.speedup > 0:
        raise UserError(f"--speedup {args.speedup}: must be positive")
    name = args.scenario or "default"
    scenario = load_scenario(name)
    key = signing_key(args)
    speedup = args.speedup if args.speedup is not None else (1.0 if (args.console or args.viz) else None)
    link = MavlinkLink(scenario, listen=("127.0.0.1", 0), signing_key=key, connect_timeout_s=args.connect_timeout,
                       quiet=True)
    log_dir = None if args.no_record else Path(args.record)
    with sigterm_as_interrupt():
        viewer = None
        swarm = SwarmProcess(name, args.seed, link.address[1], speedup=speedup, key_file=args.signing_key,
                             log_dir=log_dir)
        try:
            station = make_station(args, link, scenario, status=status)
            viewer = getattr(station, "viewer", None)  # kept: the station drops it if it fails
            wait_for_swarm(link, swarm, args.connect_timeout)
            return play(args, station, report=report)
        finally:
            try:
                swarm.close()
            finally:
                link.close()
                if viewer is not None:
                    viewer.close()


def run(args: argparse.Namespace) -> int:
    try:
        with sigterm_as_interrupt():
            results = run_with_swarm(args)
    except Terminated as exc:
        print(f"cuas run: terminated ({exc.name})", file=sys.stderr)
        return exc.exit_code
    if args.json:
        from gcs.cli import emit_json

        emit_json(result_json(results))
    return 0
