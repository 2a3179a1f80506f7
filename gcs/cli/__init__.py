"""The ``cuas`` command: one entry point, one module per subcommand.

Each subcommand lives in ``gcs/cli/<name>.py`` and exposes ``add_arguments(parser)`` and
``run(args) -> int``. Modules are imported only when their subcommand runs, so ``cuas --help``
stays fast. Every error of bad input (a bad flag, a ``UserError``: bad input, bad configuration)
is one line ``cuas SUBCOMMAND: error: ...`` on stderr and exit code 2. Ctrl-C prints
``cuas SUBCOMMAND: interrupted`` and exits 130. A reader that closes stdout early
(``cuas track --out - | head``) ends the command quietly with exit code 141 (128 + SIGPIPE, what
a shell reports for a tool killed by SIGPIPE).
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import sys
from collections.abc import Sequence

from sim_vehicles.errors import UserError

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

EXIT_USAGE = 2  # bad input: one line on stderr
EXIT_INTERRUPTED = 130  # Ctrl-C (128 + SIGINT)
EXIT_BROKEN_PIPE = 141  # stdout closed by its reader (128 + SIGPIPE)

SEED_MAX = 2**31 - 1  # the seeds numpy's generators take, and the range of ``cuas train``'s seed


def seed_type(text: str) -> int:
    """The argparse ``type`` of every ``--seed``: an integer in [0, 2**31 - 1].

    numpy's generators refuse negative seeds with a traceback deep inside the world; this makes a
    bad seed the usual one-line error (``cuas sim: error: argument --seed: ...``, exit 2).
    """
    try:
        value = int(text, 10)
    except (TypeError, ValueError):
        raise argparse.ArgumentTypeError(f"expected an integer in [0, {SEED_MAX}], got {text!r}") from None
    if not 0 <= value <= SEED_MAX:
        raise argparse.ArgumentTypeError(f"must be in [0, {SEED_MAX}], got {value}")
    return value


class ArgumentParser(argparse.ArgumentParser):
    """argparse with one-line errors and exit code 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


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


def _innermost(parser: argparse.ArgumentParser, args: argparse.Namespace) -> argparse.ArgumentParser:
    """The (sub)parser of the (sub)command ``args`` chose: ``cuas trials list``'s for ``trials list``."""
    while True:
        action = next((a for a in parser._actions if isinstance(a, argparse._SubParsersAction)), None)
        chosen = getattr(args, action.dest, None) if action is not None else None
        if chosen is None or chosen not in action.choices:
            return parser
        parser = action.choices[chosen]


def emit_json(obj: dict) -> None:
    """Machine-readable output: one JSON object on stdout."""
    sys.stdout.write(json.dumps(obj, sort_keys=False) + "\n")
    sys.stdout.flush()


def _stdout_is_closed() -> bool:
    """True when stdout is a pipe or socket whose reader has gone (a write would fail with EPIPE)."""
    try:
        import select

        fd = sys.__stdout__.fileno()
        poller = select.poll()
        poller.register(fd, select.POLLOUT)
        return any(ev & (select.POLLERR | select.POLLHUP) for _, ev in poller.poll(0))
    except (AttributeError, OSError, ValueError):  # no poll, or no stdout to ask: assume it was stdout
        return True


def silence_stdout() -> None:
    """Point stdout at /dev/null, so that flushing it at exit does not fail a second time."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.__stdout__.fileno())
        os.close(devnull)
    except (AttributeError, OSError, ValueError):
        pass


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    first = next((a for a in argv if not a.startswith("-")), None)
    # only the named subcommand's module is imported; with none (``cuas --help``), none is
    only = first if first in SUBCOMMANDS else ""
    parser = build_parser(only)
    try:
        args, extra = parser.parse_known_args(argv)
        if extra:  # named by the subcommand that did not know them: "cuas gcs: error: ..."
            _innermost(parser, args).error(f"unrecognized arguments: {' '.join(extra)}")
        if args.command is None:
            parser.print_help()
            return EXIT_USAGE
        name = f"cuas {args.command}"
        try:
            mod = _module(args.command)
        except ModuleNotFoundError:
            print(f"{name}: error: not available in this build", file=sys.stderr)
            return EXIT_USAGE
        try:
            code = int(mod.run(args) or 0)
            sys.stdout.flush()  # a closed pipe shows here, inside the handlers, not at exit
            return code
        except UserError as exc:
            print(f"{name}: error: {exc}", file=sys.stderr)
            return EXIT_USAGE
        except KeyboardInterrupt:
            print(f"{name}: interrupted", file=sys.stderr)
            return EXIT_INTERRUPTED
    except BrokenPipeError:
        if not _stdout_is_closed():  # a broken pipe of something else (a socket) is a real error
            raise
        silence_stdout()
        return EXIT_BROKEN_PIPE


if __name__ == "__main__":
    sys.exit(main())
