"""``cuas demo`` (what ``make demo`` runs): the main job, shown to a newcomer."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", default="demo-out", help="directory for the plots, logs and records")
    p.add_argument("--seed", type=int, default=0)


def run(args: argparse.Namespace) -> int:
    from gcs.cli.sim import run_trial
    from sim_vehicles.plot import Trajectory, plot_trajectory
    from sim_vehicles.scenario import load_scenario

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    scenario = load_scenario("default")
    traj = Trajectory(scenario.params)
    summary = run_trial(scenario, args.seed, "pursuit", traj)
    png = plot_trajectory(traj, out / "trajectory-default.png",
                          f"default, seed {args.seed}, pure pursuit: {summary['outcome']}")
    print(f"default scenario, seed {args.seed}, pure pursuit of the closest enemy (truth): "
          f"{summary['outcome']} after {summary['ticks']} ticks "
          f"({summary['neutralized']}/{summary['enemies']} enemies neutralized, {summary['allies_lost']} allies lost)")
    print(f"trajectory plot: {png}")
    return 0
