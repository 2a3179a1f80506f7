"""``cuas experiment``: reproduce the paper's experiments and plots (``policies.experiment``).

``--profile study`` is the study of docs/RESULTS.md, ``paper`` the paper's scale (for a Ray
cluster), ``quick`` the same questions with less power in about ten minutes on two cores, ``smoke``
a few trials for tests. Jobs run in ``--workers N`` local worker processes (0: in this process) or
on a Ray cluster (``--ray ADDRESS``, ``--ray local``). ``--resume`` and ``--report-only`` read the
profile from the sweep.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from gcs.cli import emit_json
from sim_vehicles.errors import UserError


def add_arguments(p: argparse.ArgumentParser) -> None:
    # deferred: loaded when the subcommand runs (its --help and bad flags answer at once)
    from policies.experiment_plan import PROFILE_HELP, PROFILES

    p.add_argument(
        "--profile",
        choices=list(PROFILES),
        default=None,
        help="scale of the sweep (default quick; --resume and --report-only: the sweep's own): "
        + "; ".join(f"{k}: {v}" for k, v in PROFILE_HELP.items()),
    )
    p.add_argument(
        "--out", metavar="DIR", required=True, help="output directory (results.json, summary.md, plots/, runs/, jobs/)"
    )
    p.add_argument(
        "--workers",
        type=int,
        default=2,
        metavar="N",
        help="local worker processes (default 2; 0 runs the jobs in this process)",
    )
    p.add_argument(
        "--ray", metavar="ADDRESS", help="run the jobs on the Ray cluster at ADDRESS (host:port, auto, or local)"
    )
    p.add_argument("--resume", action="store_true", help="continue the sweep in --out without redoing finished jobs")
    p.add_argument(
        "--allow-dirty",
        action="store_true",
        help="run on a work tree with uncommitted changes (recorded in the sweep); by default a sweep refuses",
    )
    p.add_argument(
        "--report-only",
        action="store_true",
        help="write results.json, the plots and summary.md from the jobs finished so far; run nothing",
    )
    p.add_argument("--json", action="store_true", help="print the claims and the time as one JSON object")
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")


def run(args: argparse.Namespace) -> int:
    # deferred: loaded when the subcommand runs (its --help and bad flags answer at once)
    from policies.experiment import run_sweep
    from policies.experiment_plan import get_profile
    from policies.jobs import make_executor

    if args.workers < 0:
        raise UserError(f"--workers {args.workers}: 0 (this process) or more")
    if args.ray is not None and not args.ray.strip():
        raise UserError("--ray: an address (host:port, auto) or local")
    if args.report_only:
        # deferred: loaded when the subcommand runs (its --help and bad flags answer at once)
        from policies.experiment import report
        from policies.experiment_store import read_profile

        recorded = read_profile(Path(args.out).resolve(), "--report-only")
        if args.profile is not None and args.profile != recorded.name:
            raise UserError(
                f"--report-only: {args.out} holds a sweep of profile {recorded.name!r}, not {args.profile!r}"
            )
        figures = report(args.out)
    else:
        if args.resume and args.profile is None:
            # deferred: loaded when the subcommand runs (its --help and bad flags answer at once)
            from policies.experiment_store import read_profile

            profile = read_profile(Path(args.out).resolve(), "--resume")
        else:
            profile = get_profile(args.profile or "quick")
        figures = run_sweep(
            profile,
            args.out,
            lambda: make_executor(args.workers, args.ray),
            resume=args.resume,
            allow_dirty=args.allow_dirty,
            stream=None if args.quiet else sys.stderr,
        )
    if args.json:
        emit_json(
            {
                "out": args.out,
                "profile": figures["profile"]["name"],
                "scale": figures["scale"],
                "complete": figures["complete"],
                "claims": {
                    k: {kk: vv for kk, vv in v.items() if kk not in ("claim", "criterion")}
                    for k, v in figures["claims"].items()
                },
                "time": figures["time"],
                "failed": sorted(figures["failed"]),
            }
        )
    else:
        print(f"{figures['scale']}\nresults in {args.out}/results.json, summary in {args.out}/summary.md")
    return 0 if (figures["complete"] or args.report_only) else 1
