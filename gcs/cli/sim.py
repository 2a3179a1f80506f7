"""``cuas sim``: trials of the world in-process with a built-in truth policy (no link, no tracker).

The yardstick of the scenarios: ``--policy random`` and ``--policy pursuit`` give the success
rates of the README's difficulty table; ``--plot`` writes the trajectory of the first trial.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

from gcs.cli import emit_json, seed_type
from policies.orders import plural
from sim_vehicles.errors import UserError


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", default="default", help="scenario name or YAML file (default: default)")
    p.add_argument("--seed", type=seed_type, default=0, help="seed of the first trial (trial k uses seed + k)")
    p.add_argument("--episodes", type=int, default=1, help="number of trials")
    p.add_argument(
        "--policy",
        choices=("pursuit", "random", "hold"),
        default="pursuit",
        help="built-in truth policy: pure pursuit of the closest enemy, random, or hover",
    )
    p.add_argument("--plot", metavar="PNG", help="write the first trial's trajectory plot here")
    p.add_argument(
        "--detections-log", metavar="FILE", help="write the first trial's detections (docs/design.md, section 5)"
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")


def make_policy(name: str, seed: int):
    # deferred: loaded when the subcommand runs (its --help and bad flags answer at once)
    from sim_vehicles.baselines import PursuitPolicy, RandomPolicy
    from sim_vehicles.world import AllyActions

    if name == "pursuit":
        return PursuitPolicy()
    if name == "random":
        return RandomPolicy(seed)
    return lambda w: AllyActions.hold(w.n_allies, w.n_gr)


def run_trial(scenario, seed: int, policy_name: str, traj=None, detlog=None) -> dict:
    # deferred: loaded when the subcommand runs (its --help and bad flags answer at once)
    from sim_vehicles.world import World

    world = World(scenario, seed=seed)
    policy = make_policy(policy_name, seed)
    if traj is not None:
        traj.record(world)
    if detlog is not None:
        detlog.write_tick(world)
    while world.alive:
        world.step(policy(world))
        if traj is not None:
            traj.record(world)
        if detlog is not None:
            detlog.write_tick(world)
    return world.summary()


def run(args: argparse.Namespace) -> int:
    # deferred: loaded when the subcommand runs (its --help and bad flags answer at once)
    from sim_vehicles.plot import Trajectory, plot_trajectory
    from sim_vehicles.scenario import load_scenario

    if args.episodes < 1:
        raise UserError(f"--episodes: must be at least 1, got {args.episodes}")
    scenario = load_scenario(args.scenario)
    detlog = None
    if args.detections_log:
        try:
            # deferred: loaded when the subcommand runs (its --help and bad flags answer at once)
            from sim_vehicles.detlog import DetectionLogWriter
        except ModuleNotFoundError:
            raise UserError("--detections-log: not available in this build") from None
        detlog = DetectionLogWriter(args.detections_log)
    outcomes = {"success": 0, "defeat": 0, "timeout": 0}
    ticks = []
    first = None
    start = time.perf_counter()
    tty = sys.stderr.isatty() and not args.json
    for k in range(args.episodes):
        traj = Trajectory(scenario.params) if (k == 0 and args.plot) else None
        summary = run_trial(scenario, args.seed + k, args.policy, traj, detlog if k == 0 else None)
        if k == 0:
            first = summary
            if detlog is not None:
                detlog.close()
            if traj is not None:
                plot_trajectory(
                    traj, args.plot, f"{scenario.name}, seed {args.seed}, {args.policy}: {summary['outcome']}"
                )
        outcomes[summary["outcome"]] += 1
        ticks.append(summary["ticks"])
        if tty and args.episodes > 1:
            sys.stderr.write(f"\r{k + 1}/{args.episodes} trials, success {outcomes['success'] / (k + 1):.0%}")
    if tty and args.episodes > 1:
        sys.stderr.write("\n")
    n = args.episodes
    rate = outcomes["success"] / n
    result = {
        "scenario": scenario.name,
        "policy": args.policy,
        "episodes": n,
        "success_rate": rate,
        "success_std": math.sqrt(rate * (1 - rate)),
        "defeats": outcomes["defeat"],
        "timeouts": outcomes["timeout"],
        "mean_steps": sum(ticks) / n,
        "wall_s": round(time.perf_counter() - start, 3),
    }
    if n == 1:
        result.update(first)
    if args.plot:
        result["plot"] = str(Path(args.plot))
    if args.json:
        emit_json(result)
    elif n == 1:
        print(
            f"{scenario.name} seed {args.seed} ({args.policy}): {first['outcome']} after {plural(first['ticks'], 'tick')}, "
            f"{first['neutralized']}/{plural(first['enemies'], 'enemy', 'enemies')} neutralized, "
            f"{plural(first['allies_lost'], 'ally', 'allies')} lost"
        )
        if args.plot:
            print(f"trajectory plot: {args.plot}")
    else:
        print(
            f"{scenario.name} ({args.policy}): success {rate:.1%} over {plural(n, 'trial')} "
            f"({plural(outcomes['defeat'], 'defeat')}, {plural(outcomes['timeout'], 'time-out')}, "
            f"mean {result['mean_steps']:.0f} ticks)"
        )
    return 0
