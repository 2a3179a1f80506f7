"""Motion models: constant velocity with white-noise acceleration, state ``[x, y, vx, vy]``.

Discrete white-noise acceleration (filterpy's ``Q_discrete_white_noise(2, dt, q, block_size=2,
order_by_dim=False)``): the acceleration ``a ~ N(0, q)`` is constant over one step, so per axis

    F = [[1, dt], [0, 1]]        Q = q [[dt^4/4, dt^3/2], [dt^3/2, dt^2]]

and the two axes are independent. ``q = accel_std^2``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np


@dataclass(frozen=True)
class ConstantVelocity:
    """Nearly-constant-velocity model with acceleration standard deviation ``accel_std_m_s2``."""

    accel_std_m_s2: float

    @staticmethod
    def transition(dt_s: float) -> np.ndarray:
        """F(dt), (4, 4)."""
        f = np.eye(4)
        f[0, 2] = f[1, 3] = dt_s
        return f

    def noise(self, dt_s: float) -> np.ndarray:
        """Q(dt), (4, 4)."""
        q = self.accel_std_m_s2**2
        a, b, c = dt_s**4 / 4.0, dt_s**3 / 2.0, dt_s**2
        return q * np.array([[a, 0, b, 0], [0, a, 0, b], [b, 0, c, 0], [0, b, 0, c]])

    def matrices(self, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
        """``(F(dt), Q(dt))``, computed once per step length (the tracker predicts by the same
        ``dt`` every tick); not to be modified."""
        return _matrices(self, float(dt_s))


@lru_cache(maxsize=64)
def _matrices(model: ConstantVelocity, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    return model.transition(dt_s), model.noise(dt_s)
