"""Plane geometry helpers used in the tick (cheap on small arrays: one ufunc each)."""

from __future__ import annotations

import math

import numpy as np

TWO_PI = 2.0 * math.pi


def wrap_angle(angle: np.ndarray | float) -> np.ndarray:
    """Wrap to [-pi, pi) (the paper's convention of adding +-2 pi until in range)."""
    return (np.asarray(angle, dtype=float) + math.pi) % TWO_PI - math.pi


def columns(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.stack((a, b), axis=1)`` of two (M,) arrays as float64, without its Python-level overhead."""
    out = np.empty((a.shape[0], 2))
    out[:, 0] = a
    out[:, 1] = b
    return out


def norm2d(v: np.ndarray) -> np.ndarray:
    """Euclidean norm over the last axis of length 2."""
    return np.hypot(v[..., 0], v[..., 1])
