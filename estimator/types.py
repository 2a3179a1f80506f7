"""Value types shared by the estimator's components and its callers."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SENSOR_KINDS = ("ground_radar", "drone_radar", "eo", "rf")


@dataclass(frozen=True)
class Scan:
    """One sensor's report at one time: positions without identities (DESIGN section 5).

    ``payload[k]`` is the class 0..3 when the sensor identified it, -1 otherwise.
    """

    t_s: float
    sensor_id: str
    sensor_kind: str
    sensor_pos_m: np.ndarray  # (2,)
    pos_m: np.ndarray  # (K, 2)
    payload: np.ndarray  # (K,) int

    def __len__(self) -> int:
        return int(self.pos_m.shape[0])
