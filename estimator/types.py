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


KIND_CODES = {k: i for i, k in enumerate(SENSOR_KINDS)}


def _dropping_flat(name: str):
    def method(self, *args, **kwargs):
        self.flat = None
        return getattr(list, name)(self, *args, **kwargs)

    method.__name__ = name
    return method


class ScanList(list):
    """A list of ``Scan`` (what every consumer sees) that also carries the same detections as
    flat arrays, as a link decoded them, so that the tracker need not concatenate some 150 small
    arrays per tick. ``flat`` is ``(kind codes (S,), sensor positions (S, 2), lengths (S,),
    positions (K, 2), payloads (K,))`` in the scans' order; any change to the list drops it."""

    flat: tuple | None

    def __init__(self, scans=(), flat: tuple | None = None) -> None:
        super().__init__(scans)
        self.flat = flat

    for _name in ("append", "extend", "insert", "remove", "pop", "clear", "sort", "reverse", "__setitem__",
                  "__delitem__", "__iadd__", "__imul__"):
        locals()[_name] = _dropping_flat(_name)
    del _name

    @classmethod
    def from_spans(cls, t_s: float, sensor_ids: list[str], kinds: list[str], sensor_pos_m: np.ndarray,
                   lo: np.ndarray, hi: np.ndarray, pos_m: np.ndarray, payload: np.ndarray) -> "ScanList":
        """The scans whose detections are rows ``lo[s]:hi[s]`` of ``pos_m`` / ``payload``."""
        lo, hi = np.asarray(lo, dtype=np.int64), np.asarray(hi, dtype=np.int64)
        lens = hi - lo
        rows = np.repeat(lo - (np.cumsum(lens) - lens), lens) + np.arange(int(lens.sum()))
        fpos, fpay = pos_m.take(rows, axis=0), payload.take(rows)
        spos = np.asarray(sensor_pos_m, dtype=np.float64).reshape(-1, 2)
        ends = np.cumsum(lens).tolist()
        scans = [Scan(t_s=t_s, sensor_id=sid, sensor_kind=kind, sensor_pos_m=spos[s], pos_m=fpos[e - n:e],
                      payload=fpay[e - n:e])
                 for s, (sid, kind, n, e) in enumerate(zip(sensor_ids, kinds, lens.tolist(), ends))]
        codes = np.array([KIND_CODES.get(k, -1) for k in kinds], dtype=np.int64)
        return cls(scans, (codes, spos, lens, fpos, fpay))
