"""What a training writes in its run directory and reads back: the metrics files (one row a
trial, cut back to a checkpoint's trials on resume), the checkpoints (resumable ``last.pt``, the
per-trial ones, ``policy.pt``), and the progress bar on stderr.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import torch

from policies import checkpoint
from policies.buffers import Buffer
from policies.files import replace_atomically
from policies.learner import Learner
from policies.train_config import TrainConfig
from sim_vehicles.config import to_mapping
from sim_vehicles.errors import UserError

METRICS = (
    "trial",
    "seed",
    "outcome",
    "ticks",
    "team_return",
    "neutralized",
    "allies_lost",
    "epsilon",
    "b_h",
    "b_a",
    "updates",
    "critic_loss",
    "actor_loss",
    "bc_loss",
    "q_filter_pass",
    "success_rate_20",
    "ticks_total",
    "wall_s",
)


def _read_checkpoint_for_resume(out: Path) -> dict[str, Any]:
    last = out / "last.pt"
    if not last.exists():
        raise UserError(f"--resume {out}: no checkpoint (last.pt) in that directory")
    return checkpoint.read(last)


_RESUME_KEYS = (
    "config",
    "learner",
    "b_h",
    "b_a",
    "numpy_rng",
    "torch_rng",
    "trials_done",
    "ticks_total",
    "history",
    "updates",
)


def _trials_done_for_resume(out: Path, ckpt: dict[str, Any]) -> int:
    """The trials that ``ckpt`` (``out/last.pt``) has played; a one-line error when it is not a
    complete training checkpoint (a policy file, say), before anything is written."""
    missing = [k for k in _RESUME_KEYS if k not in ckpt]
    if missing or not isinstance(ckpt["config"], dict) or not isinstance(ckpt["trials_done"], int):
        what = f"no {missing[0]!r}" if missing else "a bad config or trials_done"
        raise UserError(f"--resume {out}: last.pt is not a complete training checkpoint ({what})")
    return ckpt["trials_done"]


def _write_resume_trials(out: Path, ckpt: dict[str, Any], cfg: TrainConfig) -> None:
    """A resumed run's new trials count (``cuas train --resume DIR --trials N``) into ``last.pt``'s
    config and ``config.yaml`` (both atomically), before its first trial: an interruption keeps it."""
    # deferred: yaml only when a run directory is written
    import yaml

    checkpoint.write(out / "last.pt", {**ckpt, "config": {**ckpt["config"], "trials": cfg.trials}})
    text = yaml.safe_dump(to_mapping(cfg), sort_keys=False)
    replace_atomically(out / "config.yaml", lambda tmp: tmp.write_text(text))


def _finished_summary(ckpt: dict[str, Any]) -> dict[str, Any]:
    """The summary of a resumed session that has no trial left to play (``TrainingRun.summary``'s keys,
    from the checkpoint: nothing is loaded, no link is opened, no file is written; ``learner`` None)."""
    h = [bool(x) for x in ckpt["history"]]
    last = h[-20:]
    return {
        "trials": ckpt["trials_done"],
        "trials_session": 0,
        "updates": ckpt["updates"],
        "ticks": ckpt["ticks_total"],
        "ticks_session": 0,
        "wall_s": 0.0,
        "cpu_s": 0.0,
        "success_rate_last_20": sum(last) / len(last) if last else 0.0,
        "success_rate_all": sum(h) / len(h) if h else 0.0,
        "update_log": [],
        "learner": None,
    }


def _truncate_metrics(out: Path, n_trials: int) -> None:
    """Keep the first ``n_trials`` rows of the metrics files (the trials the checkpoint contains)."""
    csv_path, jl_path = out / "metrics.csv", out / "metrics.jsonl"
    if csv_path.exists():
        lines = csv_path.read_text().splitlines(keepends=True)
        csv_path.write_text("".join(lines[: 1 + n_trials]))
    if jl_path.exists():
        lines = jl_path.read_text().splitlines(keepends=True)
        jl_path.write_text("".join(lines[:n_trials]))


class _Progress:
    """A tqdm bar on stderr with the running success rate (silent when disabled)."""

    def __init__(self, total: int, initial: int, enabled: bool) -> None:
        self.bar = None
        if enabled:
            from tqdm import tqdm

            self.bar = tqdm(total=total, initial=initial, unit="trial", file=sys.stderr, dynamic_ncols=True)

    def update(self, success: float, eps: float) -> None:
        if self.bar is not None:
            self.bar.set_postfix_str(f"success {success:.0%} eps {eps:.2f}")
            self.bar.update(1)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _save(
    out_dir: Path,
    cfg: TrainConfig,
    learner: Learner,
    b_h: Buffer,
    b_a: Buffer,
    rng,
    trials_done: int,
    ticks_total: int,
    history: list[bool],
    *,
    numbered: bool = True,
) -> None:
    """Checkpoint (resumable) plus the small policy file, both atomically; ``numbered``: and the
    trial's own ``checkpoints/trial_NNNNNN.pt``."""
    conf = to_mapping(cfg)
    data = {
        "config": conf,
        "learner": learner.state(),
        "actor": learner.network_state(),
        "b_h": b_h.state(),
        "b_a": b_a.state(),
        "numpy_rng": rng.bit_generator.state,
        "torch_rng": torch.get_rng_state(),
        "trials_done": trials_done,
        "ticks_total": ticks_total,
        "history": list(history),
        "updates": learner.updates,
    }
    if numbered:
        ck = out_dir / "checkpoints" / f"trial_{trials_done:06d}.pt"
        checkpoint.write(ck, {"config": conf, "actor": learner.network_state(), "trials_done": trials_done})
    checkpoint.write(out_dir / "last.pt", data)
    checkpoint.write(
        out_dir / "policy.pt", {"config": conf, "actor": learner.network_state(), "trials_done": trials_done}
    )
