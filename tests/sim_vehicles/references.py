"""Test helpers for the world's kernels: every one of them, a switch between the compiled forms and
the readable references, and a bit-for-bit comparison."""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from unittest import mock

import numpy as np

from sim_vehicles import attacker, intake, motion, onepass, reward, sensors
from sim_vehicles.compiled import Kernel

KERNELS = list(
    {
        k.target: k
        for m in (motion, reward, onepass, sensors, attacker, intake)
        for k in vars(m).values()
        if isinstance(k, Kernel)
    }.values()
)


@contextmanager
def kernels(enabled: bool) -> Iterator[None]:
    """Every world kernel compiled (``enabled``) or its readable reference, as ``CUAS_KERNELS``
    says at a kernel's first call (each Kernel's cached choice reset, then restored)."""
    saved = [(k, k._fn) for k in KERNELS]
    with mock.patch.dict(os.environ, {"CUAS_KERNELS": "1" if enabled else "0"}):
        for k in KERNELS:
            k._fn = None
        try:
            yield
        finally:
            for k, fn in saved:
                k._fn = fn


def same(x, y, what: str) -> None:
    """Equal values of the same type, bit for bit (-0.0 is not 0.0; a NaN is a NaN, whatever its
    sign: the attacker's command for an enemy an infinite command sent to NaN is NaN either way),
    recursively through tuples."""
    if isinstance(x, tuple):
        assert type(x) is type(y) and len(x) == len(y), what
        for i, (u, v) in enumerate(zip(x, y)):
            same(u, v, f"{what}.{getattr(x, '_fields', range(len(x)))[i]}")
        return
    if not isinstance(x, np.ndarray):  # a scalar: of the same Python type
        assert type(x) is type(y), f"{what}: {type(x)} vs {type(y)}"
    if x is None:  # an optional field left unset (an EnemyState's decoy knobs outside the decoy family)
        return
    x, y = np.asarray(x), np.asarray(y)
    assert x.shape == y.shape, what
    assert x.dtype == y.dtype, f"{what}: {x.dtype} vs {y.dtype}"
    assert np.array_equal(x, y, equal_nan=True), what
    if x.dtype.kind == "f":
        assert np.array_equal(np.signbit(x) & (x == x), np.signbit(y) & (y == y)), what  # -0.0 is not 0.0
