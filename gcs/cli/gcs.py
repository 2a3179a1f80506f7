"""``cuas gcs``: the ground station, listening for a running ``cuas swarm`` (real time or lockstep).

The station learns its fleet from the link: the swarm announces its scenario (every parameter),
the trial's seed, its allies and ground radars, and its clock. ``--scenario`` is not needed; given,
it must be the swarm's (else one line and exit 2). Without ``--seed`` the first trial replays the
swarm's seed (trial i: that seed + i). The station runs whatever clock the swarm runs: a
real-time swarm ticks by itself and the station answers every tick; a ``--lockstep`` swarm is
stepped as fast as the station can. A swarm restarted while the station runs (or reset by
someone else) ends the trial in play as ``interrupted``, recorded, and the station goes on with
the new one; such a trial does not count in ``--episodes``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from gcs.cli import emit_json, seed_type
from gcs.cli.signals import Terminated, sigterm_as_interrupt
from gcs.cli.swarm import host_port
from policies.orders import plural
from policies.script_source import ScriptSource
from sim_vehicles.errors import LinkError, UserError


def add_station_arguments(p: argparse.ArgumentParser, *, from_link: bool = False) -> None:
    """The flags ``cuas gcs`` and ``cuas run`` share; ``from_link``: the scenario and the seed are
    the running swarm's unless given (``cuas gcs``)."""
    if from_link:
        p.add_argument(
            "--scenario",
            default=None,
            help="the scenario the swarm must be running, NAME or FILE.yaml (default: whatever it runs)",
        )
        p.add_argument(
            "--seed",
            type=seed_type,
            default=None,
            help="seed of the first trial (default: the swarm's; trial i uses SEED + i)",
        )
    else:
        p.add_argument("--scenario", default=None, help="scenario NAME or FILE.yaml (default: default)")
        p.add_argument(
            "--seed", type=seed_type, default=0, help="seed of the (first) trial (default 0; trial i uses SEED + i)"
        )
    p.add_argument("--episodes", type=int, default=1, metavar="N", help="play N trials, one after another (default 1)")
    p.add_argument(
        "--tactic",
        default=None,
        choices=("closest", "threat", "learned"),
        help="tactics layer: closest (the paper's rule, default), threat (threat-weighted assignment) or "
        "learned (a tactics checkpoint: --tactic-policy, default the shipped one)",
    )
    p.add_argument(
        "--tactic-policy",
        metavar="PATH.pt",
        default=None,
        help="the learned tactics layer's checkpoint (cuas train --layer tactics)",
    )
    p.add_argument(
        "--policy",
        default=None,
        metavar="heuristic|pretrained|PATH.pt",
        help="drone layer: heuristic (analytical interceptor, default), pretrained, or a checkpoint",
    )
    g = p.add_argument_group(
        "live training (the learner of cuas train beside the loop; the operator's advice is learned)"
    )
    g.add_argument(
        "--learn",
        metavar="DIR",
        help="train the drone layer while the station flies it: run directory DIR (cuas train's files); "
        "the station flies DIR's newest checkpoint, swapped in between trials",
    )
    g.add_argument(
        "--layer",
        choices=("drone", "tactics"),
        default=None,
        help="the layer --learn trains: drone (default) or tactics (the station flies the pair scorer being "
        "trained, the operator's assign orders are its advice, --policy the fixed drone layer; "
        "DIR/tactics.pt when the station stops)",
    )
    g.add_argument("--resume", action="store_true", help="continue the training in --learn DIR from its last.pt")
    g.add_argument(
        "--learn-config",
        metavar="FILE.yaml",
        help="the learner's knobs (cuas train's keys, but scenario, link, observation, tactic, trials; "
        "with --layer tactics cuas train --layer tactics's, but scenario, link, observation, trials, drone_policy)",
    )
    g.add_argument(
        "--checkpoint-every",
        type=int,
        default=None,
        metavar="N",
        help="a numbered checkpoint (and a hot swap) every N trials (default 1; last.pt after every trial)",
    )
    g.add_argument(
        "--r-h-scale",
        type=float,
        default=None,
        metavar="X",
        help="r_H = X * (+1|-1) for the operator's reward advice (and -X |u - u_H|^2 for the expert's; default 0.25)",
    )
    p.add_argument(
        "--console",
        action="store_true",
        help="operator console on stdin (a prompt on a terminal; piped lines otherwise)",
    )
    p.add_argument("--script", metavar="NAME|FILE", help="operator script: a file, or a shipped one (decoy-operator)")
    p.add_argument("--viz", action="store_true", help="meshcat viewer (its URL is printed on stderr)")
    p.add_argument(
        "--viz-host",
        default="127.0.0.1",
        metavar="ADDR",
        help="address the viewer listens on (default 127.0.0.1: this machine only)",
    )
    p.add_argument(
        "--viz-truth",
        action="store_true",
        help="show the enemies' truth in the viewer: not available over the link (the swarm does not publish truth)",
    )
    p.add_argument(
        "--record", default="runs", metavar="DIR", help="trial store, tlogs and plots under DIR (default runs/)"
    )
    p.add_argument("--no-record", action="store_true", help="record nothing (no trial store, tlog or plot)")
    p.add_argument(
        "--mirror",
        type=host_port,
        action="append",
        default=[],
        metavar="HOST:PORT",
        help="send the fused tracks as ADSB_VEHICLE to a MAVLink client there (repeatable; e.g. MAVProxy's adsb module)",
    )
    p.add_argument(
        "--max-ticks", type=int, default=None, metavar="K", help="stop each trial after K ticks (outcome 'stopped')"
    )
    p.add_argument("--signing-key", metavar="FILE", help="MAVLink 2 signing key file (32 bytes), the swarm's")
    p.add_argument("--quiet", action="store_true", help="no live status line")
    p.add_argument("--json", action="store_true", help="print the outcome as one JSON object on stdout")


def positive_seconds(text: str) -> float:
    """A duration flag: a positive number of seconds."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of seconds") from None
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"{text}: must be a positive number of seconds")
    return value


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_station_arguments(p, from_link=True)
    p.add_argument(
        "--listen",
        type=host_port,
        default=("127.0.0.1", 14550),
        metavar="HOST:PORT",
        help="where the GCS listens for the swarm (default 127.0.0.1:14550)",
    )
    p.add_argument(
        "--connect-timeout",
        type=positive_seconds,
        default=30.0,
        metavar="S",
        help="how long to wait for a swarm to be heard (default 30 s)",
    )


def check_args(args: argparse.Namespace) -> None:
    """Bad flags are one-line errors before anything starts."""
    if args.viz_truth:
        raise UserError(
            "--viz-truth: the GCS never sees truth over the link and the swarm does not publish it; "
            "use --viz (tracks), or `cuas sim` for a truth view"
        )
    if args.episodes < 1:
        raise UserError(f"--episodes {args.episodes}: at least 1")
    if args.max_ticks is not None and args.max_ticks < 1:
        raise UserError(f"--max-ticks {args.max_ticks}: at least 1")
    tactics = args.learn is not None and args.layer == "tactics"
    if tactics and (args.tactic is not None or args.tactic_policy is not None):
        raise UserError(
            "--tactic: --learn DIR --layer tactics flies the tactics layer it trains (DIR/tactics.pt when it stops)"
        )
    if args.tactic is None:
        args.tactic = "closest"
    if args.tactic_policy is not None or args.tactic == "learned":
        # deferred: torch only for a learned tactic
        from policies.tactics_net import make_tactic, tactic_spec
        from sim_vehicles.params import WorldParams

        args.tactic = tactic_spec(args.tactic, args.tactic_policy)
        make_tactic(args.tactic, WorldParams())  # a missing or wrong checkpoint: one line, before a swarm
    if args.learn is not None:
        if args.policy is not None and not tactics:
            raise UserError("--policy and --learn: a live training flies its own checkpoints")
    else:
        for flag in ("resume", "learn_config", "checkpoint_every", "r_h_scale", "layer"):
            if getattr(args, flag) not in (None, False):
                raise UserError(f"--{flag.replace('_', '-')}: only with --learn DIR")
    if args.learn is not None and args.resume:
        given = [
            f"--{f.replace('_', '-')}" for f in ("learn_config", "checkpoint_every", "r_h_scale") if getattr(args, f)
        ]
        if given:
            raise UserError(
                f"--resume continues --learn {args.learn} with its saved knobs; {', '.join(given)} cannot change them"
            )
    if args.checkpoint_every is not None and args.checkpoint_every < 1:
        raise UserError(f"--checkpoint-every {args.checkpoint_every}: at least 1")
    if args.learn is not None:  # the run directory and the knobs, before a swarm is waited for
        # deferred: torch and the learner only with --learn
        from gcs.app.learning import check_run_dir, learn_config

        check_run_dir(Path(args.learn), resume=args.resume)
        if tactics:
            # deferred: torch and the learner only with --learn
            from gcs.app.learning import learn_tactics_config

            if args.resume and not _is_tactics_run(Path(args.learn)):
                raise UserError(f"--learn {args.learn} --resume --layer tactics: not a tactics-layer training")
            learn_tactics_config(
                args.learn_config,
                {"r_h_scale": args.r_h_scale},
                scenario="default",
                drone_policy=args.policy or "heuristic",
            )
        else:
            learn_config(args.learn_config, {"r_h_scale": args.r_h_scale}, scenario="default", tactic=args.tactic)
    if tactics:
        args.tactic = f"learned (training {args.learn})"
    if args.policy is None:
        args.policy = "heuristic" if args.learn is None or tactics else f"learned ({args.learn})"
    elif args.policy not in ("heuristic", "pretrained") and not Path(args.policy).is_file():
        raise UserError(f"--policy {args.policy}: no such checkpoint file (or use heuristic, pretrained)")
    if args.script is not None:
        ScriptSource.load(args.script)  # a bad script fails here, naming FILE:LINE


def _is_tactics_run(out: Path) -> bool:
    # deferred: torch only with --learn
    from policies import checkpoint

    return checkpoint.read(out / "last.pt").get("layer") == "tactics"


def signing_key(args: argparse.Namespace) -> bytes | None:
    if not args.signing_key:
        return None
    # deferred: loaded when the subcommand runs (its --help and bad flags answer at once)
    from sim_vehicles.protocol import codec

    try:
        return codec.load_signing_key(args.signing_key)
    except codec.SigningError as exc:
        raise UserError(str(exc)) from None


def make_station(args: argparse.Namespace, link, scenario, *, status: bool = True):
    """The ``Station`` the flags ask for (its crew: tactic and drone layer; console and script
    sources, viewer, store, mirror)."""
    # deferred: loaded when the subcommand runs (its --help and bad flags answer at once)
    from gcs.app.station import Crew, Station, StationConfig
    from gcs.console import open_sources

    learning = tactics = None
    if args.learn is not None and args.layer == "tactics":
        # deferred: torch and the learner only with --learn
        from gcs.app.learning import LiveTactics, learn_tactics_config

        cfg = learn_tactics_config(
            args.learn_config,
            {"checkpoint_every": args.checkpoint_every, "r_h_scale": args.r_h_scale},
            scenario=scenario.name,
            drone_policy=args.policy,
        )
        tactics = LiveTactics(cfg, args.learn, scenario=scenario, resume=args.resume)
        crew = Crew(link, scenario, tactic=args.tactic, policy=args.policy, learned_tactic=tactics.tactic)
    elif args.learn is not None:
        # deferred: torch and the learner only with --learn
        from gcs.app.learning import LiveLearning, learn_config

        cfg = learn_config(
            args.learn_config,
            {"checkpoint_every": args.checkpoint_every or 1, "r_h_scale": args.r_h_scale},
            scenario=scenario.name,
            tactic=args.tactic,
        )
        learning = LiveLearning(cfg, args.learn, scenario=scenario, resume=args.resume)
        crew = Crew(link, scenario, tactic=args.tactic, learned=learning.policy, expert=learning.expert)
    else:
        crew = Crew(link, scenario, tactic=args.tactic, policy=args.policy)
    reply_out = sys.stderr if args.json else sys.stdout
    sources = open_sources(console=args.console, script=args.script, out=reply_out)
    viewer = None
    if args.viz:
        try:
            # deferred: meshcat only with --viz
            from gcs.viewer import Viewer

            viewer = Viewer(scenario.params, out=sys.stderr, host=args.viz_host)
        except Exception as exc:  # no meshcat, no free port: the station runs without a window
            print(f"cuas: viewer not available ({exc}); running without it", file=sys.stderr)
    cfg = StationConfig(
        record=None if args.no_record else args.record,
        mirror=tuple(args.mirror),
        status=status and not args.quiet,
        max_ticks=args.max_ticks,
        console_tty=bool(args.console and sys.stdin.isatty()),
        status_every_s=10.0 if args.console and sys.stdin.isatty() else None,
    )
    return Station(link, crew, cfg, sources=sources, viewer=viewer, out=reply_out, learning=learning, tactics=tactics)


def describe(res, label: str = "") -> list[str]:
    """The human-readable outcome of one trial, and where its records are."""
    # the status line's last tick is the tick reached: one more than the ticks played (tick 1 is the reset's)
    head = (
        f"{label}{res.outcome} after {plural(res.ticks, 'tick')} (at tick {res.ticks + 1}): "
        f"{plural(res.neutralized, 'enemy', 'enemies')} neutralized, "
        f"{plural(res.allies_lost, 'ally', 'allies')} lost, {plural(res.interventions, 'operator intervention')} "
        f"({res.clock}, {res.wall_s:.1f} s)"
    )
    lines = [head]
    if res.interrupted_by:
        lines.append(f"  interrupted: {res.interrupted_by}")
    if res.trial_id is not None:
        lines.append(
            f"  trial record: {res.record} (trial {res.trial_id}; `cuas trials show {res.trial_id}"
            f"{'' if str(res.record).startswith('runs/') else ' --record ' + str(Path(res.record).parent)}`)"
        )
    if res.tlog:
        lines.append(f"  tlog: {res.tlog} (mavlogdump.py reads it)")
    if res.png:
        lines.append(f"  trajectory plot: {res.png}")
    for ev in res.lost_links:
        if ev["event"] == "lost":
            lines.append(
                f"  D{ev['drone']} lost its link at tick {ev['tick']}"
                + (f"; its target went to D{ev['to']}" if "to" in ev else "")
            )
    return lines


def result_json(results: list) -> dict:
    """``--json``: one trial's outcome, or for several the list and the success rate."""
    if len(results) == 1:
        return results[0].as_dict()
    ok = sum(r.outcome == "success" for r in results)
    last = results[-1].as_dict()
    return {
        **last,
        "episodes": len(results),
        "success_rate": ok / len(results),
        "outcomes": [r.outcome for r in results],
        "trials": [r.as_dict() for r in results],
    }


def play(args: argparse.Namespace, station, *, report: bool = True) -> list:
    """Run ``--episodes`` trials with the station; print each outcome (unless ``--json`` or not ``report``)."""

    results = []
    base = args.seed
    if base is None:  # the swarm's seed (``cuas gcs`` without --seed)
        info = station.link.swarm
        base = info.seed if info is not None else 0
    if station.learning is not None:  # a resumed training goes on with the seeds after its trials
        base += station.learning.run.trials_done
    if station.tactics is not None:
        base += station.tactics.trials_done
    played = 0
    try:
        while played < args.episodes:
            res = station.run_trial(base + played)
            if res is None:  # the operator quit before the next trial began
                break
            results.append(res)
            if res.outcome != "interrupted":  # a trial the link took away does not count
                played += 1
            if report and not args.json:
                label = (
                    f"trial {played}/{args.episodes}: " if args.episodes > 1 and res.outcome != "interrupted" else ""
                )
                print("\n".join(describe(res, label)), flush=True)
                if res.outcome == "interrupted" and not station.quit:
                    print("  the station goes on with the new trial", flush=True)
            if station.quit:
                break
    except LinkError as exc:
        raise UserError(f"the link failed: {exc}") from None
    finally:
        station.close()
    return results


def check_scenario(wanted: str | None, info) -> None:
    """``--scenario``, when given, must be what the swarm runs (the link's fleet is the swarm's)."""
    # deferred: loaded when the subcommand runs (its --help and bad flags answer at once)
    from sim_vehicles.scenario import load_scenario

    if wanted is None:
        return
    mine = load_scenario(wanted)
    if mine != info.scenario:
        raise UserError(
            f"--scenario {wanted}: the swarm at {info.address[0]}:{info.address[1]} runs "
            f"{info.scenario.name}{'' if mine.name != info.scenario.name else ' with other parameters'}; "
            f"start the GCS without --scenario, or the swarm with --scenario {wanted}"
        )


def run(args: argparse.Namespace) -> int:

    try:
        with sigterm_as_interrupt():  # SIGTERM/SIGHUP take Ctrl-C's path: the trial recorded, all closed
            return _run(args)
    except Terminated as exc:
        print(f"cuas gcs: terminated ({exc.name})", file=sys.stderr)
        return exc.exit_code


def _run(args: argparse.Namespace) -> int:
    # deferred: loaded when the subcommand runs (its --help and bad flags answer at once)
    from gcs.link.mavlink import MavlinkLink
    from sim_vehicles.scenario import load_scenario

    check_args(args)
    if args.scenario is not None:
        load_scenario(args.scenario)  # a bad name or file is an error before anything starts
    key = signing_key(args)
    try:
        link = MavlinkLink(
            None, listen=args.listen, signing_key=key, connect_timeout_s=args.connect_timeout, quiet=args.json
        )
    except OSError as exc:
        raise UserError(f"--listen {args.listen[0]}:{args.listen[1]}: cannot bind ({exc.strerror or exc})") from None
    print(
        f"cuas gcs: listening on {link.address[0]}:{link.address[1]} for a swarm "
        f"({args.tactic} tactic, {args.policy} drone layer)",
        file=sys.stderr,
        flush=True,
    )
    try:
        try:
            info = link.wait_for_swarm()
        except LinkError as exc:
            raise UserError(str(exc)) from None
        check_scenario(args.scenario, info)
        if not args.json:
            print(f"cuas gcs: {info.describe()}", file=sys.stderr, flush=True)
        station = make_station(args, link, info.scenario)
        results = play(args, station)
    finally:
        link.close()
    if args.json:
        emit_json(result_json(results))
    return 0
