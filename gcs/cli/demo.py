"""``cuas demo`` (what ``make demo`` runs): the decoy attack both ways, over the real link.

Two ``cuas run`` trials of the ``decoy`` scenario, each a ``cuas swarm`` subprocess and the
ground station in this process over MAVLink/UDP, lockstep: the AI alone (``closest`` tactic,
heuristic drone layer), then the same with the shipped operator script ``decoy-operator``
in the loop. Prints both outcomes side by side and where the plots, tlogs and records went.

Ctrl-C, SIGTERM and SIGHUP stop it the same clean way (the trial in play recorded as ``aborted``,
its swarm stopped; see ``cuas run``): exit code 130 for Ctrl-C, 143 for SIGTERM, 129 for SIGHUP.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from gcs.cli import build_parser, emit_json, seed_type
from gcs.cli.run import EPILOG, run_with_swarm
from gcs.cli.signals import Terminated, sigterm_as_interrupt

WAYS = (("AI alone", []), ("operator in the loop", ["--script", "decoy-operator"]))


def add_arguments(p: argparse.ArgumentParser) -> None:

    p.epilog = EPILOG
    p.add_argument(
        "--out", default="demo-out", help="directory for the trial store, plots and tlogs (default demo-out/)"
    )
    p.add_argument("--seed", type=seed_type, default=0, help="seed of the decoy trial (default 0)")
    p.add_argument("--tactic", default="closest", choices=("closest", "threat"), help="tactics layer (default closest)")
    p.add_argument("--json", action="store_true", help="print both outcomes as one JSON object")


def _table(rows: list[tuple[str, str, str]]) -> str:
    w0 = max(len(r[0]) for r in rows)
    w1 = max(len(r[1]) for r in rows)
    return "\n".join(f"  {a:<{w0}}  {b:<{w1}}  {c}" for a, b, c in rows)


def run(args: argparse.Namespace) -> int:

    try:
        with sigterm_as_interrupt():
            return _run(args)
    except Terminated as exc:
        print(f"cuas demo: terminated ({exc.name})", file=sys.stderr)
        return exc.exit_code


def _run(args: argparse.Namespace) -> int:

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    parser = build_parser("run")
    results = []
    for label, extra in WAYS:
        if not args.json:
            print(f"decoy attack, seed {args.seed}, {args.tactic} tactic: {label} ...", flush=True)
        run_args = parser.parse_args(
            [
                "run",
                "--scenario",
                "decoy",
                "--seed",
                str(args.seed),
                "--tactic",
                args.tactic,
                "--record",
                str(out),
                *extra,
            ]
            + (["--json"] if args.json else [])
        )
        (res,) = run_with_swarm(run_args, status=not args.json, report=False)
        results.append(res)
        if not args.json:
            print(f"  {res.outcome} after {res.ticks} ticks ({res.wall_s:.1f} s)", flush=True)
    if args.json:
        emit_json({"ai_alone": results[0].as_dict(), "operator": results[1].as_dict()})
        return 0
    a, o = results
    rows = [
        ("", "AI alone", "operator in the loop (--script decoy-operator)"),
        ("outcome", a.outcome, o.outcome),
        ("ticks", str(a.ticks), str(o.ticks)),
        ("enemies neutralized", f"{a.neutralized}/3", f"{o.neutralized}/3"),
        ("allies lost", str(a.allies_lost), str(o.allies_lost)),
        ("operator interventions", str(a.interventions), str(o.interventions)),
        ("wall time", f"{a.wall_s:.1f} s", f"{o.wall_s:.1f} s"),
        ("trajectory plot", str(a.png), str(o.png)),
        ("tlog (blue link)", str(a.tlog), str(o.tlog)),
        ("trial record", f"trial {a.trial_id}", f"trial {o.trial_id}"),
    ]
    print()
    print(
        f"The decoy attack (scenario decoy, seed {args.seed}): 5 allies vs 3 enemies; two decoys loiter by the "
        "restricted area and flee, the real threat comes from the other side."
    )
    print(_table(rows))
    print(f"  trial store: {a.record}  (`cuas trials list --record {out}`)")
    verdict = {("defeat", "success"): "the closest-enemy tactic alone is deceived; the operator defeats the attack."}
    print(verdict.get((a.outcome, o.outcome), f"AI alone: {a.outcome}; with the operator: {o.outcome}."))
    return 0
