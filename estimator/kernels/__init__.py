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
"""

from __future__ import annotations

from estimator.kernels.association import assign_rounds  # the tactics' threat assignment calls it
from estimator.kernels.warm import compile_all

__all__ = ["assign_rounds", "compile_all"]
