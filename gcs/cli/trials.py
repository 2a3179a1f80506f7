"""``cuas trials list|show ID|export --demonstrations OUT``: read the trial store (``gcs.store``)."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from gcs.cli import emit_json
from gcs.store import HUMAN_SOURCES, SOURCES, TrialStore
from policies.orders import plural
from sim_vehicles.errors import UserError

EXIT_NOTHING_TO_EXPORT = 1  # no demonstration sample in the trials looked at: one line on stderr, no file written
EXPORT_EPILOG = (
    "Exit status: 0 written; 1 nothing to export (no demonstration span with samples of those sources in the "
    "trials: no file is written); 2 bad input (a missing store, an unknown trial)."
)


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--record", metavar="DIR", default="runs", help="the store's directory (default: runs/)")
    p.add_argument("--json", action="store_true", help="print one JSON object")


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="action", metavar="ACTION", parser_class=type(p))
    _common(sub.add_parser("list", help="every recorded trial, one line each"))
    show = sub.add_parser("show", help="one trial: header, sample counts, interventions, demonstrations")
    show.add_argument("id", type=int, help="trial id (from list)")
    _common(show)
    export = sub.add_parser(
        "export", help="write demonstration samples to a human-buffer file (.npz)", epilog=EXPORT_EPILOG
    )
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


def _ids(ids: Sequence[int]) -> str:
    """``1-3, 5``: trial ids as runs of consecutive ones."""
    runs: list[list[int]] = []
    for i in sorted(set(ids)):
        if runs and i == runs[-1][1] + 1:
            runs[-1][1] = i
        else:
            runs.append([i, i])
    return ", ".join(str(a) if a == b else f"{a}-{b}" for a, b in runs)


def nothing_to_export(store: TrialStore, trial_ids: Sequence[int], sources: Sequence[str], out: str) -> str:
    """The one line of an export that finds nothing: which trials were looked at, and why none counts."""
    what = "samples" if set(sources) == set(SOURCES) else " or ".join(s for s in SOURCES if s in sources) + " samples"
    written = f"nothing written to {out}" + (" (the file there is left as it was)" if Path(out).exists() else "")
    if not trial_ids:
        return f"nothing to export: no trials in {store.path}; {written}"
    ids = list(dict.fromkeys(trial_ids))
    looked = f"trial {ids[0]}" if len(ids) == 1 else f"trials {_ids(ids)}"
    looked += f" of {store.path}: " + ("it holds no" if len(ids) == 1 else "none holds a")
    spanned = [i for i in ids if store.demonstrations(i)]
    why = ""
    if spanned:
        who = f"trial {spanned[0]} has" if len(spanned) == 1 else f"trials {_ids(spanned)} have"
        why = f" ({who} spans, with no {what} in them)"
    return (
        f"nothing to export from {looked} demonstration span ('demo start' ... 'demo stop', at the console or "
        f"in a script) with {what}{why}; {written}"
    )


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
        trial_ids = [store.trial(i).id for i in args.trial] if args.trial else [t.id for t in store.trials()]
        if not any(store.demonstration_count(i, sources=sources) for i in trial_ids):
            print(
                f"cuas trials: error: {nothing_to_export(store, trial_ids, sources, args.demonstrations)}",
                file=sys.stderr,
            )
            return EXIT_NOTHING_TO_EXPORT
        n = store.export_demonstrations(args.demonstrations, trial_ids=trial_ids, sources=sources)
        if args.json:
            emit_json({"out": str(args.demonstrations), "samples": n, "trials": trial_ids, "sources": list(sources)})
        else:
            print(
                f"wrote {plural(n, 'demonstration sample')} from {plural(len(trial_ids), 'trial')} "
                f"to {args.demonstrations}"
            )
        return 0
