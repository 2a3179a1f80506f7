"""``cuas bench NAME``: one benchmark, printed as a table or (``--json``) one flat JSON object.

Each benchmark is a function ``run(quick: bool) -> dict[str, float]`` in the package that owns
what it measures; this module only maps names to them.
"""

from __future__ import annotations

import argparse
import importlib
import platform

from gcs.cli import emit_json
from sim_vehicles.errors import UserError

BENCHES = {
    "world": "sim_vehicles.bench",
    "link": "gcs.link.bench",
    "track": "estimator.bench",
    "train": "policies.bench",
    "gcs": "gcs.app.bench",
}


def calibration() -> dict[str, float]:
    """Two figures of the machine itself, so that runs on different machines can be compared: the
    time of one numpy operation on a tiny array (what the simulation's per-tick cost is made of) and
    of a pure-Python loop. Best of 5, a fraction of a second."""
    import timeit

    import numpy as np

    a = np.ones((5, 2))
    small = min(timeit.repeat(lambda: a + a, number=20_000, repeat=5)) / 20_000
    loop = min(timeit.repeat("for i in range(10_000): pass", number=20, repeat=5)) / 20 / 10_000
    return {"calib_numpy_small_op_us": round(small * 1e6, 3), "calib_python_loop_ns": round(loop * 1e9, 2)}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("name", choices=sorted(BENCHES), help="which benchmark")
    p.add_argument("--json", action="store_true", help="print one flat JSON object")
    p.add_argument("--quick", action="store_true", help="fewer repetitions (a smoke run)")


def run(args: argparse.Namespace) -> int:
    try:
        mod = importlib.import_module(BENCHES[args.name])
    except ModuleNotFoundError as exc:
        raise UserError(f"benchmark {args.name!r} is not available in this build ({exc.name})") from None
    if args.name == "train":  # the training's figures over both links: the ground station builds them
        # deferred: loaded when the subcommand runs (its --help and bad flags answer at once)
        from gcs.link.launch import make_link

        figures = dict(mod.run(quick=args.quick, make_link=make_link))
    else:
        figures = dict(mod.run(quick=args.quick))
    figures.setdefault("machine", f"{platform.machine()} {platform.processor() or ''}".strip())
    figures.update(calibration())
    if args.json:
        emit_json(figures)
    else:
        width = max(len(k) for k in figures)
        for k, v in figures.items():
            print(f"{k:<{width}}  {v:.4g}" if isinstance(v, float) else f"{k:<{width}}  {v}")
    return 0
