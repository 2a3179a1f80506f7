"""``cuas trials list|show ID|export --demonstrations OUT``: read the trial store (``gcs.store``)."""

from __future__ import annotations

import argparse

from gcs.cli import emit_json
from gcs.store import HUMAN_SOURCES, SOURCES, TrialStore
from policies.orders import plural
from sim_vehicles.errors import UserError


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--record", metavar="DIR", default="runs", help="the store's directory (default: runs/)")
    p.add_argument("--json", action="store_true", help="print one JSON object")


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="action", metavar="ACTION", parser_class=type(p))
    _common(sub.add_parser("list", help="every recorded trial, one line each"))
    show = sub.add_parser("show", help="one trial: header, sample counts, interventions, demonstrations")
    show.add_argument("id", type=int, help="trial id (from list)")
    _common(show)
    export = sub.add_parser("export", help="write demonstration samples to a human-buffer file (.npz)")
    export.add_argument("--demonstrations", metavar="OUT", required=True, help="output file (.npz)")
    export.add_argument(
        "--trial", metavar="ID", type=int, action="append", help="only this trial (repeatable; default: every trial)"
    )
    export.add_argument(
        "--source",
        choices=(*SOURCES, "human", "any"),
        default="human",
        help="which samples inside the spans: human = operator and expert (default)",
    )
    _common(export)


def _row(t) -> dict:
    d = t.as_dict()
    d["outcome"] = t.outcome
    return d


def run(args: argparse.Namespace) -> int:

    if args.action is None:
        raise UserError("say what to do: list, show ID or export --demonstrations OUT")
    with TrialStore.open(args.record) as store:
        if args.action == "list":
            rows = []
            for t in store.trials():
                d = _row(t)
                d["samples"] = sum(store.sample_counts(t.id).values())
                d["interventions"] = len(store.interventions(t.id))
                rows.append(d)
            if args.json:
                emit_json({"trials": rows})
            elif not rows:
                print(f"no trials in {store.path}")
            else:
                print(
                    f"{'id':>4}  {'scenario':<12} {'seed':>6}  {'tactic':<8} {'policy':<11} {'outcome':<8} "
                    f"{'ticks':>6} {'samples':>8} {'interv':>6}  started"
                )
                for d in rows:
                    print(
                        f"{d['id']:>4}  {d['scenario']:<12.12} {str(d['seed']):>6}  {str(d['tactic']):<8.8} "
                        f"{str(d['policy']):<11.11} {d['outcome'] or '-':<8} {d['ticks']:>6} {d['samples']:>8} "
                        f"{d['interventions']:>6}  {d['started_at']}"
                    )
            return 0
        if args.action == "show":
            t = store.trial(args.id)
            obj = {
                "trial": _row(t),
                "samples": store.sample_counts(t.id),
                "interventions": store.interventions(t.id),
                "demonstrations": store.demonstrations(t.id),
            }
            if args.json:
                emit_json(obj)
                return 0
            for k, v in obj["trial"].items():
                print(f"{k:<11} {v}")
            print("samples     " + ", ".join(f"{k} {v}" for k, v in obj["samples"].items()))
            spans = ", ".join(
                f"{d['start_tick']}-{d['stop_tick'] if d['stop_tick'] is not None else 'end'}"
                for d in obj["demonstrations"]
            )
            print(f"demos       {len(obj['demonstrations'])}" + (f": {spans}" if spans else ""))
            print(f"interventions {len(obj['interventions'])}")
            for i in obj["interventions"]:
                print(f"  @{i['tick']:<6} {i['kind']:<9} {i['command']}")
            return 0
        # export
        sources = {"human": HUMAN_SOURCES, "any": SOURCES}.get(args.source, (args.source,))
        n = store.export_demonstrations(args.demonstrations, trial_ids=args.trial, sources=sources)
        trial_ids = args.trial or [t.id for t in store.trials()]
        if args.json:
            emit_json({"out": str(args.demonstrations), "samples": n, "trials": trial_ids, "sources": list(sources)})
        else:
            print(
                f"wrote {plural(n, 'demonstration sample')} from {plural(len(trial_ids), 'trial')} "
                f"to {args.demonstrations}"
            )
        return 0
