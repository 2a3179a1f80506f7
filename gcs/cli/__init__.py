"""The ``cuas`` command: one entry point, one module per subcommand.

Each subcommand lives in ``gcs/cli/<name>.py`` and exposes ``add_arguments(parser)`` and
``run(args) -> int``. Modules are imported only when their subcommand runs, so ``cuas --help``
stays fast. A ``UserError`` (bad input, bad configuration) prints one line and exits 2.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
from typing import Sequence

from sim_vehicles.config import UserError

# name -> one-line help. Each has a module gcs/cli/<module>.py
SUBCOMMANDS: dict[str, str] = {
    "swarm": "launch the SITL swarm for a scenario",
    "gcs": "run the ground station",
    "run": "swarm and GCS as two processes over the link: one trial to the end",
    "train": "HITL training of the drone layer",
    "eval": "success rate of a tactic and policy on a scenario",
    "track": "replay a detection log through the estimator",
    "trials": "the trial store: list, show, export",
    "experiment": "reproduce the paper's experiments and plots",
    "bench": "run a benchmark (world, link, track, train, gcs)",
    "sim": "one in-process trial of the world with a built-in policy (no link, no estimator)",
    "demo": "the main job of make demo",
}


class ArgumentParser(argparse.ArgumentParser):
    """argparse with one-line errors and exit code 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message}\n")


def _module(name: str):
    return importlib.import_module(f"gcs.cli.{name.replace('-', '_')}")


def build_parser(only: str | None = None) -> ArgumentParser:
    """The parser, with the arguments of subcommand ``only`` (every subcommand's for None)."""
    parser = ArgumentParser(prog="cuas", description="hitl-cuas: counter-drone SITL ground station with HITL deep RL")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=ArgumentParser)
    for name, help_text in SUBCOMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        if only is None or only == name:
            try:
                mod = _module(name)
            except ModuleNotFoundError as exc:
                if exc.name != f"gcs.cli.{name}":
                    raise
                continue
            mod.add_arguments(p)
    return parser


def emit_json(obj: dict) -> None:
    """Machine-readable output: one JSON object on stdout."""
    sys.stdout.write(json.dumps(obj, sort_keys=False) + "\n")
    sys.stdout.flush()


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    first = next((a for a in argv if not a.startswith("-")), None)
    # only the named subcommand's module is imported; with none (``cuas --help``), none is
    only = first if first in SUBCOMMANDS else ""
    parser = build_parser(only)
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    try:
        mod = _module(args.command)
    except ModuleNotFoundError:
        print(f"cuas {args.command}: not available in this build", file=sys.stderr)
        return 2
    try:
        return int(mod.run(args) or 0)
    except UserError as exc:
        print(f"cuas {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"cuas {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
