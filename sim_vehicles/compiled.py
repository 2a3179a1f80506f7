"""Readable first, compiled second: every compiled kernel has a readable reference beside it.

A hot loop of the project is written twice, on purpose and only twice: as a readable NumPy (or
torch) function in the production module that owns the model, with its math in the docstring,
and as a numba kernel of the same signature in that package's ``kernels`` module. The readable
one is the reference: the tests hold the compiled one to it, and a researcher changes the model
there first. ``@kernel("package.kernels:name")`` on the readable function makes it a ``Kernel``
that calls the compiled version, or the reference when the environment says so:

    CUAS_KERNELS=0 cuas run --scenario decoy     # every kernel's readable reference form

The choice is made once per kernel, at its first call (the compiled module, and numba with it,
is imported then). ``Kernel.reference`` and ``Kernel.compiled()`` give either form directly.
"""

from __future__ import annotations

import functools
import importlib
import os
from collections.abc import Callable
from typing import Any

ENV = "CUAS_KERNELS"


def enabled() -> bool:
    """False when ``CUAS_KERNELS`` is ``0`` (or ``off``, ``false``, ``no``): run the references."""
    return os.environ.get(ENV, "1").strip().lower() not in ("0", "off", "false", "no")


class Kernel:
    """A readable reference function and the compiled kernel that replaces it at run time."""

    def __init__(self, reference: Callable[..., Any], target: str) -> None:
        module, _, name = target.partition(":")
        if not module or not name:
            raise ValueError(f"kernel target {target!r}: expected 'package.module:function'")
        self.reference = reference
        self.target = target
        self._fn: Callable[..., Any] | None = None
        functools.update_wrapper(self, reference)

    def compiled(self) -> Callable[..., Any]:
        module, _, name = self.target.partition(":")
        return getattr(importlib.import_module(module), name)

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        fn = self._fn
        if fn is None:
            fn = self._fn = self.compiled() if enabled() else self.reference
        return fn(*args, **kwargs)


def kernel(target: str) -> Callable[[Callable[..., Any]], Kernel]:
    """Decorator: the function is the reference of the compiled kernel ``target``."""

    def wrap(fn: Callable[..., Any]) -> Kernel:
        return Kernel(fn, target)

    return wrap
