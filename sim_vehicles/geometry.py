"""Plane geometry helpers used in the tick (cheap on small arrays: one ufunc each)."""

from __future__ import annotations

import math

import numpy as np

TWO_PI = 2.0 * math.pi


def wrap_angle(angle: np.ndarray | float) -> np.ndarray:
    """Wrap to [-pi, pi) (the paper's convention of adding +-2 pi until in range)."""
    return (np.asarray(angle, dtype=float) + math.pi) % TWO_PI - math.pi


def norm2d(v: np.ndarray) -> np.ndarray:
    """Euclidean norm over the last axis of length 2."""
    return np.hypot(v[..., 0], v[..., 1])


def within(dx: np.ndarray, dy: np.ndarray, r: float) -> np.ndarray:
    """``np.hypot(dx, dy) <= r``, exactly, without computing ``hypot`` everywhere (it is ~5x the
    cost of the rest): ``dx*dx + dy*dy`` is within a few ulp of the exact square, so pairs whose
    square is clear of ``r*r`` by a relative 1e-9 are decided by it, and ``hypot`` settles the
    rest: the boundary, non-finite values, and squares small enough to have lost precision."""
    q = dx * dx + dy * dy
    r2 = r * r
    tiny = 1e-280
    out = (q <= r2 * (1.0 - 1e-9)) & (q >= tiny)
    near = ~out & ~((q > r2 * (1.0 + 1e-9)) & (r2 >= tiny))
    if near.any():
        out[near] = np.hypot(dx[near], dy[near]) <= r
    return out
