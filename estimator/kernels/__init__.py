"""The tracker's compiled kernels (numba): the second form of each readable kernel.

Readable first, compiled second (``sim_vehicles.compiled``): every hot loop of the tracker is a
NumPy function in the component module that owns its math, with the math in its docstring, and
a numba kernel of the same signature here, in the module of the same name:

    estimator/kalman.py       estimator/kernels/kalman.py       predict, update, update_rows, fuse_measurements
    estimator/gating.py       estimator/kernels/gating.py       strip_pairs, gate
    estimator/association.py  estimator/kernels/association.py  min_cost_assignment, assign, assign_rounds
    estimator/passes.py       estimator/kernels/passes.py       first_pass, rescue_pairs, weak_split,
                                                                fused_updates, mark_updated
    estimator/initiator.py    estimator/kernels/initiator.py    births
    estimator/classify.py     estimator/kernels/classify.py     update, payload_of
    estimator/measurement.py  estimator/kernels/measurement.py  detection_cov
    estimator/detections.py   estimator/kernels/detections.py   flatten
    estimator/lifecycle.py    estimator/kernels/lifecycle.py    ground_radar_beams, life_cycle, snapshot

(``estimator/kernels/base.py``: the compiler's settings and the helpers the kernels share.) The
readable function, decorated ``@kernel("estimator.kernels.MODULE:NAME")``, runs the kernel, or
itself when ``CUAS_KERNELS=0``; ``tests/estimator/test_kernels.py`` holds each kernel to it. The
kernels take the named tuples of ``estimator.types`` and of their component modules, the
tracks' record array (``types.TRACK_DTYPE``), and C-contiguous float64 / int64 arrays. They do the readable form's arithmetic in its order (no
``fastmath``), so they give the same numbers; where they search differently (grids of cells
instead of every pair) they find the same pairs.

The first call in a fresh environment compiles (about a minute for all of them) and writes the
machine code beside the sources (``__pycache__``); later processes load it in about half a
second. ``python -m estimator.kernels`` (``make kernels``) compiles them all (``compile_all``).

numba keys a kernel's cache to its own module's source only: a kernel that calls one of another
module (``passes.first_pass`` calls ``gating.gate``, all of them ``base``'s helpers) would keep
the old code of that one, and a renamed named tuple of a cached signature would fail to load.
So the package's sources and the named tuples and records its kernels take are hashed together
on import (``_check_cache``): when that changes, the package's cache files go and every kernel
compiles afresh.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np

from estimator.kernels import (
    association,
    base,
    classify,
    detections,
    gating,
    initiator,
    kalman,
    lifecycle,
    measurement,
    passes,
    warm,
)
from estimator.kernels.association import assign_rounds  # the tactics' threat assignment calls it
from estimator.kernels.warm import compile_all
from estimator.types import TRACK_DTYPE

__all__ = ["assign_rounds", "compile_all"]

# every kernel module, and warm: it builds an argument of every type the kernels take
_MODULES = (association, base, classify, detections, gating, initiator, kalman, lifecycle, measurement, passes, warm)


def _fingerprint() -> str:
    """A hash of the package's sources and of the fields of the types in the kernels' signatures."""
    h = hashlib.sha256()
    here = Path(__file__).parent
    for f in sorted(here.glob("*.py")):
        h.update(f.name.encode() + f.read_bytes())
    named = [v if isinstance(v, type) else type(v) for m in _MODULES for v in vars(m).values() if hasattr(v, "_fields")]
    types = {t for t in named if issubclass(t, tuple)}
    for t in sorted(types, key=lambda t: (t.__module__, t.__qualname__)):
        h.update(repr((t.__module__, t.__qualname__, t._fields)).encode())
    h.update(repr(np.dtype(TRACK_DTYPE).descr).encode())
    return h.hexdigest()


def _check_cache() -> None:
    """Drop the package's numba cache files when the fingerprint is not the one they were made with."""
    cache = Path(__file__).parent / "__pycache__"
    stamp, want = cache / "kernels.fingerprint", _fingerprint()
    try:
        if stamp.read_text() == want:
            return
    except OSError:
        pass
    try:
        cache.mkdir(exist_ok=True)
        for f in [*cache.glob("*.nbi"), *cache.glob("*.nbc")]:
            f.unlink(missing_ok=True)
        stamp.write_text(want)
    except OSError:  # a read-only install: numba caches elsewhere (its user cache), nothing to drop here
        pass


_check_cache()
