"""``cuas run``: the main job. The swarm (a ``cuas swarm`` subprocess) and the ground station (this
process) over MAVLink/UDP on loopback, one trial (or ``--episodes N``) to the end.

Lockstep as fast as possible, unless ``--console`` or ``--viz`` (or ``--speedup``) ask for real
time. Prints a live one-line status and the outcome; writes the trial record, the blue link's
tlog and the trajectory plot, and says where they are.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from gcs.cli.gcs import add_station_arguments, check_args, make_station, play, result_json, signing_key
from sim_vehicles.config import UserError


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_station_arguments(p)
    p.add_argument("--speedup", type=float, default=None, metavar="X",
                   help="real time at X times the world's clock (default: lockstep, or 1 with --console/--viz)")
    p.add_argument("--connect-timeout", type=float, default=60.0, metavar="S",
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
        self.log = tempfile.TemporaryFile(mode="w+") if log_dir is None else open(log_dir / "swarm.log", "w+")
        self.proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=self.log, stderr=subprocess.STDOUT)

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
    log_dir = None
    if not args.no_record:
        log_dir = Path(args.record)
        log_dir.mkdir(parents=True, exist_ok=True)
    swarm = SwarmProcess(name, args.seed, link.address[1], speedup=speedup, key_file=args.signing_key, log_dir=log_dir)
    try:
        station = make_station(args, link, scenario, status=status)
        wait_for_swarm(link, swarm, args.connect_timeout)
        return play(args, station, report=report)
    finally:
        swarm.close()
        link.close()


def run(args: argparse.Namespace) -> int:
    results = run_with_swarm(args)
    if args.json:
        from gcs.cli import emit_json

        emit_json(result_json(results))
    return 0
