"""``cuas eval``: success rate of a tactic and a drone-layer policy on a scenario (held-out seeds)."""

from __future__ import annotations

import argparse
import sys

from gcs.cli import emit_json, seed_type
from policies.orders import plural


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--tactic",
        choices=("closest", "threat", "learned"),
        default="threat",
        help="tactics layer (default threat; learned: a tactics checkpoint, --tactic-policy)",
    )
    p.add_argument(
        "--tactic-policy",
        metavar="PATH.pt",
        help="the learned tactics layer's checkpoint (cuas train --layer tactics; default the shipped one)",
    )
    p.add_argument(
        "--policy",
        default="heuristic",
        metavar="heuristic|pretrained|PATH.pt",
        help="drone layer: the analytical interceptor, the shipped checkpoint, or a checkpoint file",
    )
    p.add_argument("--scenario", default="default", metavar="NAME|FILE.yaml", help="scenario (default default)")
    p.add_argument("--episodes", type=int, default=100, help="number of trials (default 100)")
    p.add_argument("--seed", type=seed_type, default=0, help="evaluation seeds are SEED*100000 + i (default 0)")
    p.add_argument("--link", choices=("mavlink", "inproc"), default="inproc", help="link to the world (default inproc)")
    p.add_argument(
        "--observation",
        choices=("tracks", "truth"),
        default="tracks",
        help="tracks from the estimator (default) or truth (in-process ablation)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    import torch

    # deferred: loaded when the subcommand runs (its --help and bad flags answer at once)
    from gcs.link.launch import make_link
    from policies.evaluate import evaluate
    from policies.tactics_net import tactic_spec

    torch.set_num_threads(1)
    bar = None

    def on_episode(i, r, results):
        nonlocal bar
        if bar is None and not args.no_progress:
            from tqdm import tqdm

            bar = tqdm(total=args.episodes, initial=0, unit="trial", file=sys.stderr, dynamic_ncols=True)
        if bar is not None:
            ok = sum(x.outcome == "success" for x in results) / len(results)
            bar.set_postfix_str(f"success {ok:.0%}")
            bar.update(1)

    try:
        res = evaluate(
            scenario=args.scenario,
            tactic=tactic_spec(args.tactic, args.tactic_policy),
            policy=args.policy,
            episodes=args.episodes,
            seed=args.seed,
            link=args.link,
            observation=args.observation,
            on_episode=on_episode,
            make_link=make_link,
        )
    finally:
        if bar is not None:
            bar.close()
    outcomes = res.pop("outcomes")
    if args.json:
        emit_json(res)
    else:
        print(
            f"{args.tactic if args.tactic_policy is None else args.tactic_policy} + {args.policy} on {args.scenario}: success {res['success_rate']:.1%} "
            f"(std {res['success_std']:.3f}) over {plural(res['episodes'], 'episode')}; "
            f"{plural(res['defeats'], 'defeat')}, {plural(res['timeouts'], 'time-out')}, "
            f"{res['mean_steps']:.0f} ticks on average"
        )
    del outcomes
    return 0
