"""The policies' tactics layers for the RL environments of ``sim_vehicles.env``.

``sim_vehicles`` cannot import the policies (it is the lowest layer), so its PettingZoo env takes
its tactics layer from above: ``parallel_env(scenario, assign=TruthTactic("learned", params))``.
``TruthTactic`` flies ``closest``, ``threat``, ``learned`` (the shipped checkpoint) or
``learned:PATH`` (``policies.tactics_net.make_tactic``) on the world's truth: the launched, living
enemies as exact tracks whose ids are their indices (``policies.tracks.from_truth``, as
``--observation truth`` does), and maps the tactic's rows back to enemy indices.
"""

from __future__ import annotations

import numpy as np

from policies.tactics_net import make_tactic
from policies.tracks import from_truth
from sim_vehicles.params import WorldParams


class TruthTactic:
    """``world -> (N,) enemy index per ally (-1: none)``, with ``reset()``: the env's ``assign``."""

    def __init__(self, spec: str, params: WorldParams) -> None:
        self.spec = spec
        self.tactic = make_tactic(spec, params)

    def reset(self) -> None:
        self.tactic.reset()

    def __call__(self, world) -> np.ndarray:
        tracks = from_truth(world)
        rows = self.tactic.assign(world.allies.pos_m, world.allies.functional.copy(), tracks)
        return np.where(rows >= 0, tracks.ids[np.maximum(rows, 0)] if len(tracks) else -1, -1).astype(np.int64)
