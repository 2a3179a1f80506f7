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
import sys
from pathlib import Path

from gcs.cli import emit_json
from gcs.cli.gcs import (
    add_station_arguments,
    check_args,
    make_station,
    play,
    positive_seconds,
    result_json,
    signing_key,
)
from gcs.cli.signals import Terminated, sigterm_as_interrupt
from gcs.link.launch import SwarmProcess, wait_for_swarm
from sim_vehicles.errors import UserError

EPILOG = (
    "Exit status: 0 done; 2 bad input; 130 Ctrl-C; 143 SIGTERM (129 SIGHUP). Ctrl-C, SIGTERM and SIGHUP "
    "end it the same clean way: the trial in play is recorded as aborted, the swarm and the viewer are stopped."
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.epilog = EPILOG
    add_station_arguments(p)
    p.add_argument(
        "--speedup",
        type=float,
        default=None,
        metavar="X",
        help="real time at X times the world's clock (default: lockstep, or 1 with --console/--viz)",
    )
    p.add_argument(
        "--connect-timeout",
        type=positive_seconds,
        default=60.0,
        metavar="S",
        help="how long to wait for the swarm to start (default 60 s)",
    )


def run_with_swarm(args: argparse.Namespace, *, status: bool = True, report: bool = True) -> list:
    """Start the swarm, run the station's trials against it, stop the swarm; the ``TrialResult``s."""
    # deferred: loaded when the subcommand runs (its --help and bad flags answer at once)
    from gcs.link.mavlink import MavlinkLink
    from sim_vehicles.scenario import load_scenario

    check_args(args)
    if args.speedup is not None and not args.speedup > 0:
        raise UserError(f"--speedup {args.speedup}: must be positive")
    name = args.scenario or "default"
    scenario = load_scenario(name)
    key = signing_key(args)
    speedup = args.speedup if args.speedup is not None else (1.0 if (args.console or args.viz) else None)
    link = MavlinkLink(
        scenario, listen=("127.0.0.1", 0), signing_key=key, connect_timeout_s=args.connect_timeout, quiet=True
    )
    log_dir = None if args.no_record else Path(args.record)
    with sigterm_as_interrupt():
        viewer = None
        swarm = SwarmProcess(
            name, args.seed, link.address[1], speedup=speedup, key_file=args.signing_key, log_dir=log_dir
        )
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
        emit_json(result_json(results))
    return 0
