"""``cuas bench NAME``: one benchmark, printed as a table or (``--json``) one flat JSON object.

Each benchmark is a function ``run(quick: bool) -> dict[str, float]`` in the package that owns
what it measures; this module only maps names to them.
"""

from __future__ import annotations

import argparse
import importlib
import platform

from sim_vehicles.config import UserError

BENCHES = {
    "world": "sim_vehicles.bench",
    "link": "gcs.link.bench",
    "track": "estimator.bench",
    "train": "policies.bench",
    "gcs": "gcs.app.bench",
}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("name", choices=sorted(BENCHES), help="which benchmark")
    p.add_argument("--json", action="store_true", help="print one flat JSON object")
    p.add_argument("--quick", action="store_true", help="fewer repetitions (a smoke run)")


def run(args: argparse.Namespace) -> int:
    try:
        mod = importlib.import_module(BENCHES[args.name])
    except ModuleNotFoundError as exc:
        raise UserError(f"benchmark {args.name!r} is not available in this build ({exc.name})") from None
    figures = dict(mod.run(quick=args.quick))
    figures.setdefault("machine", f"{platform.machine()} {platform.processor() or ''}".strip())
    if args.json:
        from gcs.cli import emit_json

        emit_json(figures)
    else:
        width = max(len(k) for k in figures)
        for k, v in figures.items():
            print(f"{k:<{width}}  {v:.4g}" if isinstance(v, float) else f"{k:<{width}}  {v}")
    return 0
