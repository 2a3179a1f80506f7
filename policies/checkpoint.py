"""Checkpoint files: ``torch.save`` of state dicts plus the config that produced them.

A training checkpoint (``trial_NNNNNN.pt``) holds everything to resume (networks, optimisers,
buffers, random states, counters); a policy file (``policy.pt``) only what the drone layer needs
to act (the actor and its observation encoding). Both carry ``FORMAT`` and the config mapping;
``load_policy`` accepts either. Every failure is a one-line ``UserError``.
"""

from __future__ import annotations

import io
from importlib import resources
from pathlib import Path
from typing import Any

import torch

from policies.drone import Actor, obs_dim
from policies.files import replace_atomically
from sim_vehicles.errors import UserError

FORMAT = "hitl-cuas/drone-layer/1"


def pretrained_path() -> Path:
    """The checkpoint shipped in the package (``--policy pretrained``)."""
    ref = resources.files("policies") / "pretrained" / "policy.pt"
    return Path(str(ref))


def read(path: str | Path) -> dict[str, Any]:
    """Load a checkpoint dict from ``path`` (CPU), validating the format tag."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"checkpoint {path}: no such file")
    try:
        data = torch.load(io.BytesIO(path.read_bytes()), map_location="cpu", weights_only=False)
    except Exception as exc:  # torch raises many kinds on a corrupt file
        raise UserError(f"checkpoint {path}: cannot be read ({type(exc).__name__})") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise UserError(f"checkpoint {path}: not a hitl-cuas drone-layer checkpoint (format {FORMAT} expected)")
    return data


def write(path: str | Path, data: dict[str, Any]) -> None:
    """Atomic save: write to a temporary file next to ``path``, then rename."""
    replace_atomically(path, lambda tmp: torch.save({"format": FORMAT, **data}, tmp))


def load_policy(path: str | Path) -> tuple[Actor, bool, dict[str, Any]]:
    """(actor in eval mode, obs_velocity, config mapping) from a policy or training checkpoint."""
    data = read(path)
    cfg = data.get("config", {})
    try:
        obs_velocity = bool(cfg.get("obs_velocity", False))
        hidden = tuple(int(h) for h in cfg.get("hidden", (64, 64)))
        actor = Actor(obs_dim(obs_velocity), hidden)
        actor.load_state_dict(data["actor"])
    except (KeyError, RuntimeError, TypeError, ValueError) as exc:
        raise UserError(
            f"checkpoint {path}: incompatible with this drone layer ({type(exc).__name__}: {str(exc).splitlines()[0][:120]})"
        ) from None
    actor.eval()
    return actor, obs_velocity, cfg
