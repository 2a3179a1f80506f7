"""The record layouts of the wire that the codec and the compiled passes (``kernels``) both read."""

from __future__ import annotations

import numpy as np

DET_PER_MSG = 48
"""Detections per CUAS_DETECTIONS message."""

# CUAS_DETECTIONS in wire order, as a numpy record: both ends build and read them in bulk
DET_DTYPE = np.dtype([("tick", "<u4"), ("res_mm", "<u2"), ("dx", "<i2", (DET_PER_MSG,)), ("dy", "<i2", (DET_PER_MSG,)),
                      ("part", "u1"), ("parts", "u1"), ("count", "u1"), ("info", "u1", (DET_PER_MSG,))])
