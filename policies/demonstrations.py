"""Samples of the drone layer and the demonstration file that carries them between tools.

``Samples`` is a batch, one row per (tick, drone), with the source of each command (the
operator, the pseudo-human expert, or the AI); ``cuas trials export --demonstrations`` writes
the human ones with ``save_demonstrations`` and ``cuas train --demonstrations`` reads them with
``load_demonstrations`` into the human buffer B_H. The file is an uncompressed ``.npz`` (see
``docs/gcs.md`` for its arrays).
"""

from __future__ import annotations

import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sim_vehicles.errors import UserError

HUMAN_SOURCES = ("operator", "expert")
DEMO_FORMAT = "hitl-cuas-demonstrations/1"


@dataclass(frozen=True, kw_only=True)
class Samples:
    """A batch of samples, one row per (tick, drone); ``source`` holds the command's source."""

    trial: np.ndarray  # (K,) int
    tick: np.ndarray  # (K,) int
    drone: np.ndarray  # (K,) int, the drone's index (sysid - 1)
    obs: np.ndarray  # (K, D) float
    action: np.ndarray  # (K, A) float
    reward: np.ndarray  # (K,) float: the world's reward
    next_obs: np.ndarray  # (K, D) float
    done: np.ndarray  # (K,) bool
    source: np.ndarray  # (K,) str: operator | expert | ai
    reward_h: np.ndarray  # (K,) float: the human reward advice r_H (``reward D +1|-1``), 0 without

    def __len__(self) -> int:
        return int(self.tick.shape[0])

    @property
    def human(self) -> np.ndarray:
        """(K,) bool: the samples whose command came from a human (operator or expert)."""
        return np.isin(self.source, HUMAN_SOURCES)


def empty_samples(obs_dim: int = 0, act_dim: int = 0) -> Samples:
    z = np.zeros(0, dtype=np.int64)
    return Samples(
        trial=z,
        tick=z.copy(),
        drone=z.copy(),
        obs=np.zeros((0, obs_dim)),
        action=np.zeros((0, act_dim)),
        reward=np.zeros(0),
        next_obs=np.zeros((0, obs_dim)),
        done=np.zeros(0, dtype=bool),
        source=np.zeros(0, dtype="<U8"),
        reward_h=np.zeros(0),
    )


def save_demonstrations(out: str | Path, samples: Samples) -> None:
    """Write ``samples`` as an uncompressed ``.npz`` (see ``docs/gcs.md`` for the arrays)."""
    out = Path(out)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        with open(out, "wb") as f:  # a file object: numpy does not append ".npz" to the name
            np.savez(
                f,
                format=np.array(DEMO_FORMAT),
                trial=samples.trial,
                tick=samples.tick,
                drone=samples.drone,
                obs=samples.obs,
                action=samples.action,
                reward=samples.reward,
                next_obs=samples.next_obs,
                done=samples.done,
                source=samples.source.astype("<U8"),
                reward_h=samples.reward_h,
            )
    except OSError as exc:
        raise UserError(f"cannot write {out} ({exc.strerror})") from None


def load_demonstrations(path: str | Path) -> Samples:
    """Read a file written by ``cuas trials export --demonstrations``: human-buffer samples."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            if "format" not in z.files or str(z["format"]) != DEMO_FORMAT:
                raise UserError(f"{path}: not a demonstration file ({DEMO_FORMAT})")
            data = {k: z[k] for k in Samples.__dataclass_fields__ if k in z.files}
            data.setdefault("reward_h", np.zeros(len(data["tick"])))
            return Samples(**data)
    except (OSError, ValueError, KeyError, zipfile.BadZipFile) as exc:
        raise UserError(f"{path}: cannot read demonstrations ({exc})") from None
