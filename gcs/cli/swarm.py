"""``cuas swarm``: launch the SITL swarm of a scenario (one MAVLink endpoint per vehicle)."""

from __future__ import annotations

import argparse
import json
import signal
import sys

from gcs.cli import seed_type
from policies.orders import plural
from sim_vehicles.errors import UserError


def host_port(text: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep or not port.isdigit() or not (0 < int(port) < 65536):
        raise argparse.ArgumentTypeError(f"expected HOST:PORT, got {text!r}")
    return (host or "127.0.0.1", int(port))


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", default="default", help="scenario NAME or FILE.yaml (default: default)")
    p.add_argument(
        "--seed", type=seed_type, default=None, help="seed of the first trial (a reset from the GCS picks its own)"
    )
    p.add_argument(
        "--gcs",
        type=host_port,
        default=("127.0.0.1", 14550),
        metavar="HOST:PORT",
        help="where the vehicles send (the GCS listens there; default 127.0.0.1:14550)",
    )
    clock = p.add_mutually_exclusive_group()
    clock.add_argument(
        "--lockstep", action="store_true", help="advance one tick per step request of the GCS (the default)"
    )
    clock.add_argument(
        "--speedup", type=float, default=None, metavar="X", help="real time: one tick every dt/X seconds"
    )
    p.add_argument("--host", default="127.0.0.1", help="address the endpoints bind to (default loopback)")
    p.add_argument(
        "--port-base",
        type=int,
        default=0,
        help="fixed ports: ally i at BASE+i, radar g at BASE+200+g, clock at BASE+250 (default: ephemeral)",
    )
    p.add_argument(
        "--red-port", type=int, default=0, help="port of the red link's attacker endpoint (default: ephemeral)"
    )
    p.add_argument("--signing-key", metavar="FILE", help="MAVLink 2 signing key file (32 bytes)")
    p.add_argument("--tlog", metavar="FILE", help="record the blue link as a .tlog (mavlogdump.py reads it)")
    p.add_argument(
        "--detections-log", metavar="FILE", help="write every tick's sensor scans (docs/design.md, section 5)"
    )
    p.add_argument("--duration", type=float, default=None, help="stop after this many seconds of wall time")
    p.add_argument(
        "--json", action="store_true", help="print the endpoints' ports, and the counts at exit, as JSON lines"
    )
    p.add_argument(
        "--busy-poll-us",
        type=float,
        default=None,
        metavar="US",
        help="lockstep: poll up to US microseconds before sleeping on the next request "
        "(default 2000; 0: always sleep; never with one CPU)",
    )


def run(args: argparse.Namespace) -> int:
    # deferred: loaded when the subcommand runs (its --help and bad flags answer at once)
    from sim_vehicles.protocol import codec
    from sim_vehicles.swarm import Swarm, SwarmConfig

    key = None
    if args.signing_key:
        try:
            key = codec.load_signing_key(args.signing_key)
        except codec.SigningError as exc:
            raise UserError(str(exc)) from None
    if args.speedup is not None and not (args.speedup > 0):
        raise UserError(f"--speedup: must be positive, got {args.speedup}")
    if args.busy_poll_us is not None and not (0 <= args.busy_poll_us <= 1e6):
        raise UserError(f"--busy-poll-us: must be between 0 and 1000000, got {args.busy_poll_us:g}")
    cfg = SwarmConfig(
        scenario=args.scenario,
        seed=args.seed,
        gcs=args.gcs,
        host=args.host,
        port_base=args.port_base,
        red_port=args.red_port,
        lockstep=args.speedup is None,
        speedup=args.speedup or 1.0,
        signing_key=key,
        tlog=args.tlog,
        detections_log=args.detections_log,
        **({} if args.busy_poll_us is None else {"busy_poll_s": args.busy_poll_us * 1e-6}),
    )
    try:
        swarm = Swarm(cfg)
    except OSError as exc:
        raise UserError(f"cannot open the endpoints: {exc.strerror or exc}") from None
    interrupted = False

    def _stop(signum, frame):  # SIGINT or SIGTERM: stop serving, close the logs, print the counts
        nonlocal interrupted
        interrupted = interrupted or signum == signal.SIGINT
        if not swarm.running:  # a second Ctrl-C while closing: give up at once
            raise KeyboardInterrupt
        swarm.running = False

    # installed before "ready" is announced: a stop requested at any moment after it ends in the
    # exit counters, never in a KeyboardInterrupt half-way through a statement
    signal.signal(signal.SIGINT, _stop)
    signal.signal(signal.SIGTERM, _stop)
    try:
        if key is None:
            print("cuas swarm: MAVLink link is unauthenticated (no --signing-key)", file=sys.stderr)
        info = {
            "event": "ready",
            "gcs": f"{cfg.gcs[0]}:{cfg.gcs[1]}",
            "mode": "lockstep" if cfg.lockstep else f"speedup {cfg.speedup:g}",
            "scenario": swarm.scenario.name,
            **swarm.addresses(),
        }
        if args.json:
            print(json.dumps(info), flush=True)
        else:
            print(
                f"cuas swarm: {swarm.scenario.name}, {plural(swarm.world.n_allies, 'ally', 'allies')}, "
                f"{plural(swarm.world.n_enemies, 'enemy', 'enemies')}, "
                f"{info['mode']}, sending to {info['gcs']} (clock port {info['clock']})",
                flush=True,
            )
        if swarm.running:
            swarm.run(duration_s=args.duration)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        stats = swarm.stats()
        swarm.close()
        if args.json:
            print(json.dumps({"event": "exit", **stats}), flush=True)
    if interrupted:  # Ctrl-C: stopped cleanly, then "cuas swarm: interrupted" and 130 like every subcommand
        raise KeyboardInterrupt
    return 0  # SIGTERM (how `cuas run` stops its swarm) or --duration: a normal end
