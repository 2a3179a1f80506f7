"""``cuas train``: headless HITL training of the drone layer (``policies.learner``).

Every field of ``policies.train_config.TrainConfig`` is a flag (``--name-with-dashes``) and a key of the
``--config FILE.yaml``; flags override the file, the file overrides the defaults. The run
directory gets ``config.yaml``, ``metrics.csv``/``metrics.jsonl`` (one row per trial),
``updates.jsonl`` (first updates' losses), ``last.pt`` (resumable), ``policy.pt`` (the actor)
and ``checkpoints/trial_NNNNNN.pt`` every ``--checkpoint-every`` trials. ``--resume DIR`` continues
a run with the configuration saved in it: ``--trials N`` extends it (N at least the trials done), any
other training flag or ``--config`` is an error, and a run with no trial left says so (no rate).
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import sys
import textwrap
import time
import typing
from pathlib import Path

from gcs.cli import emit_json, seed_type
from policies.orders import plural
from sim_vehicles.config import load_yaml
from sim_vehicles.errors import LinkError, UserError


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def field_docs(cls) -> dict[str, str]:
    """The docstring under each field of a dataclass (the one-line help of its flag)."""
    try:
        tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    except (OSError, TypeError, SyntaxError):
        return {}
    docs, body = {}, tree.body[0].body
    for a, b in zip(body, body[1:]):
        if (
            isinstance(a, ast.AnnAssign)
            and isinstance(a.target, ast.Name)
            and isinstance(b, ast.Expr)
            and isinstance(b.value, ast.Constant)
            and isinstance(b.value.value, str)
        ):
            docs[a.target.id] = b.value.value.strip().splitlines()[0]
    return docs


def add_config_arguments(p: argparse.ArgumentParser, cls, skip: set[str] = frozenset()) -> None:
    """One flag per field of the frozen config dataclass ``cls`` but ``skip`` (defaults suppressed: we merge)."""
    hints = typing.get_type_hints(cls)
    docs = field_docs(cls)
    for f in dataclasses.fields(cls):
        if not f.init or f.name in skip:
            continue
        tp = hints[f.name]
        origin, args = typing.get_origin(tp), typing.get_args(tp)
        doc = docs.get(f.name, "")
        if f.default is not dataclasses.MISSING:
            doc = f"{doc} (default {f.default!r})".strip()
        kw: dict = {"dest": f.name, "default": argparse.SUPPRESS, "help": doc}
        if tp is bool:
            p.add_argument(_flag(f.name), action=argparse.BooleanOptionalAction, **kw)
        elif origin is typing.Literal:
            p.add_argument(_flag(f.name), choices=list(args), **kw)
        elif origin is tuple:
            item = args[0]
            p.add_argument(_flag(f.name), nargs="+", type=item, metavar="N" if item is int else "NAME", **kw)
        elif type(None) in args:  # float | None
            inner = next(a for a in args if a is not type(None))
            p.add_argument(_flag(f.name), type=inner, **kw)
        elif f.name == "seed":  # negative seeds: the one-line error of every --seed
            p.add_argument(_flag(f.name), type=seed_type, **kw)
        else:
            p.add_argument(_flag(f.name), type=tp, **kw)


def add_arguments(p: argparse.ArgumentParser) -> None:
    # deferred: loaded when the subcommand runs (its --help and bad flags answer at once)
    from policies.train_config import TrainConfig

    p.add_argument("--config", metavar="FILE.yaml", help="training configuration (keys = the flags' names with _)")
    p.add_argument("--out", metavar="DIR", help="run directory (must not exist or be empty); default runs/train-TIME")
    p.add_argument(
        "--resume",
        metavar="DIR",
        help="continue the run in DIR from its last checkpoint, with the configuration saved there; "
        "the only training flag it takes is --trials N, to extend the run to N trials in all "
        "(N >= the trials done; written back into DIR/config.yaml)",
    )
    p.add_argument(
        "--layer",
        choices=("drone", "tactics"),
        default="drone",
        help="which layer learns: the drone layer (default) or the tactics layer, whose knobs are "
        "policies.tactics_learning.TacticsConfig's, with its own defaults (scenario decoy-family, 300 trials, "
        "expert threat or watch-operator, advice 0.2; the drone layer is fixed: --drone-policy)",
    )
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_config_arguments(p, TrainConfig)
    # deferred: loaded when the subcommand runs (its --help and bad flags answer at once)
    from policies.tactics_learning import TacticsConfig

    add_config_arguments(p, TacticsConfig, skip={f.name for f in dataclasses.fields(TrainConfig)})


def _given(args: argparse.Namespace, cls) -> list[str]:
    return [f.name for f in dataclasses.fields(cls) if hasattr(args, f.name)]


def config_from_args(args: argparse.Namespace):
    # deferred: loaded when the subcommand runs (its --help and bad flags answer at once)
    from policies.tactics_learning import TacticsConfig, tactics_config
    from policies.train_config import TrainConfig, config_from

    cls, build = (TacticsConfig, tactics_config) if args.layer == "tactics" else (TrainConfig, config_from)
    other = TrainConfig if cls is TacticsConfig else TacticsConfig
    own = {f.name for f in dataclasses.fields(cls)}
    stray = [n for n in _given(args, other) if n not in own]
    if stray:
        raise UserError(f"{_flag(stray[0])}: not a knob of the {args.layer} layer's training")
    data: dict = {}
    if getattr(args, "config", None):
        loaded = load_yaml(args.config)
        if not isinstance(loaded, dict):
            raise UserError(f"{args.config}: expected a mapping at the top level")
        data.update(loaded)
    for f in dataclasses.fields(cls):
        if hasattr(args, f.name):
            v = getattr(args, f.name)
            data[f.name] = tuple(v) if isinstance(v, list) else v
    where = args.config if getattr(args, "config", None) else "train"
    return build(data, where)


def resume_conflicts(args: argparse.Namespace) -> list[str]:
    """The flags given with ``--resume`` that would change the saved configuration (all but ``--trials``)."""
    # deferred: loaded when the subcommand runs (its --help and bad flags answer at once)
    from policies.tactics_learning import TacticsConfig
    from policies.train_config import TrainConfig

    given = ["--config"] if getattr(args, "config", None) else []
    names = [f.name for f in dataclasses.fields(TrainConfig)]
    names += [f.name for f in dataclasses.fields(TacticsConfig) if f.name not in names]
    return given + [_flag(n) for n in names if n != "trials" and hasattr(args, n)]


def _train(train, *a, **k) -> dict:
    """``train``, a link that fails (its swarm not starting, not answering) a one-line error."""
    # deferred: loaded when the subcommand runs (its --help and bad flags answer at once)
    from gcs.link.launch import make_link

    try:
        return train(*a, make_link=make_link, **k)
    except LinkError as exc:
        raise UserError(f"the link failed: {exc} (the checkpoints so far are kept: --resume)") from None


def run(args: argparse.Namespace) -> int:
    import torch

    # deferred: loaded when the subcommand runs (its --help and bad flags answer at once)
    from policies.training import train

    torch.set_num_threads(1)
    if args.layer == "tactics":
        return _run_tactics(args)
    if args.resume:
        if args.out and Path(args.out) != Path(args.resume):
            raise UserError("--resume DIR and --out DIR name different directories")
        out = Path(args.resume)
        if not out.is_dir():
            raise UserError(f"--resume {out}: no such run directory")
        conflicts = resume_conflicts(args)
        if conflicts:
            raise UserError(
                f"--resume {out} continues the saved configuration; {', '.join(conflicts)} cannot change "
                "(only --trials extends the run)"
            )
        trials = getattr(args, "trials", None)
        result = _train(train, None, out, resume=True, trials=trials, progress=not args.no_progress)
    else:
        cfg = config_from_args(args)
        out = Path(args.out) if args.out else Path("runs") / time.strftime("train-%Y%m%d-%H%M%S")
        result = _train(train, cfg, out, progress=not args.no_progress)
    summary = {k: v for k, v in result.items() if k not in ("update_log", "learner")}
    summary["out"] = str(out)
    if summary["trials_session"] == 0:  # a resumed run with no trial left: no session, no rate
        summary["ticks_per_s"] = None
        note = f"nothing to do: {out} has finished its {plural(summary['trials'], 'trial')}; --trials M to extend it"
        if args.json:
            emit_json(summary)
            print(note, file=sys.stderr)
        else:
            print(note)
        return 0
    summary["ticks_per_s"] = summary["ticks_session"] / max(summary["wall_s"], 1e-9)
    if args.json:
        emit_json(summary)
    else:
        session = summary["trials_session"]
        this = f", {session} in this session" if session < summary["trials"] else ""  # a resumed run
        print(
            f"trained {plural(summary['trials'], 'trial')}{this} ({plural(summary['ticks'], 'tick')}, "
            f"{plural(summary['updates'], 'update')}, "
            f"{summary['ticks_per_s']:.0f} ticks/s): success over the last 20 trials "
            f"{summary['success_rate_last_20']:.0%}; policy in {out / 'policy.pt'}"
        )
    return 0


def _run_tactics(args: argparse.Namespace) -> int:
    """``cuas train --layer tactics``: ``policies.tactics_learning.train_tactics``."""
    # deferred: loaded when the subcommand runs (its --help and bad flags answer at once)
    from policies.tactics_learning import train_tactics

    if args.resume:
        out = Path(args.resume)
        if args.out and Path(args.out) != out:
            raise UserError("--resume DIR and --out DIR name different directories")
        if not out.is_dir():
            raise UserError(f"--resume {out}: no such run directory")
        conflicts = resume_conflicts(args)
        if conflicts:
            raise UserError(f"--resume {out} continues the saved configuration; {', '.join(conflicts)} cannot change")
        result = _train(train_tactics, None, out, resume=True, progress=not args.no_progress)
    else:
        cfg = config_from_args(args)
        out = Path(args.out) if args.out else Path("runs") / time.strftime("tactics-%Y%m%d-%H%M%S")
        result = _train(train_tactics, cfg, out, progress=not args.no_progress)
    summary = {k: v for k, v in result.items() if k != "scorer"}
    summary["out"] = str(out)
    if args.json:
        emit_json(summary)
    else:
        print(
            f"trained the tactics layer {plural(summary['trials'], 'trial')} "
            f"({plural(summary['updates'], 'update')}): success over the last 20 trials "
            f"{summary['success_rate_last_20']:.0%}; tactics in {out / 'tactics.pt'}"
        )
    return 0
