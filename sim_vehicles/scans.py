"""Value types shared by the estimator's components and its callers."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SENSOR_KINDS = ("ground_radar", "drone_radar", "eo", "rf")


@dataclass(frozen=True)
class Scan:
    """One sensor's report at one time: positions without identities (docs/design.md, section 5).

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


def _filled(name: str):
    """A ``list`` method that first builds the pending scans (reads)."""

    def method(self, *args, **kwargs):
        if self._pending is not None:
            self._fill()
        return getattr(list, name)(self, *args, **kwargs)

    method.__name__ = name
    return method


def _dropping_flat(name: str):
    """A ``list`` method that changes the list: builds the pending scans, then drops ``flat``."""

    def method(self, *args, **kwargs):
        if self._pending is not None:
            self._fill()
        self.flat = None
        return getattr(list, name)(self, *args, **kwargs)

    method.__name__ = name
    return method


class ScanList(list):
    """A list of ``Scan`` (what every consumer sees) that also carries the same detections as
    flat arrays, as a link decoded them, so that the tracker need not concatenate some 150 small
    arrays per tick. ``flat`` is ``(kind codes (S,), sensor positions (S, 2), lengths (S,),
    positions (K, 2), payloads (K,))`` in the scans' order; any change to the list drops it.

    ``from_spans`` builds the ``Scan`` objects only when the list is first read (iterated,
    indexed, measured, compared, copied, pickled): the tracker reads ``flat`` alone, and at 50
    allies the 150 objects cost more than the rest of the link's decoding of a tick. Every
    ``list`` method that reads or changes the contents is wrapped to build them first, and so
    are the C paths that bypass them (``[] + scans`` goes to ``__radd__``)."""

    flat: tuple | None = None
    _pending = None  # class defaults: unpickling fills a new object before it sets its state

    def __init__(self, scans=(), flat: tuple | None = None) -> None:
        super().__init__(scans)
        self.flat = flat

    def _fill(self) -> None:
        make, self._pending = self._pending, None
        list.extend(self, make())

    for _name in (
        "__iter__",
        "__len__",
        "__getitem__",
        "__contains__",
        "__reversed__",
        "__repr__",
        "__eq__",
        "__ne__",
        "__lt__",
        "__le__",
        "__gt__",
        "__ge__",
        "__add__",
        "__mul__",
        "__rmul__",
        "copy",
        "index",
        "count",
        "__reduce_ex__",
        "__sizeof__",
    ):
        locals()[_name] = _filled(_name)
    for _name in (
        "append",
        "extend",
        "insert",
        "remove",
        "pop",
        "clear",
        "sort",
        "reverse",
        "__setitem__",
        "__delitem__",
        "__iadd__",
        "__imul__",
    ):
        locals()[_name] = _dropping_flat(_name)
    del _name
    __hash__ = None

    def __radd__(self, other):
        if not isinstance(other, list):
            return NotImplemented
        return other + list(self)

    @classmethod
    def from_spans(
        cls,
        t_s: float,
        sensor_ids,
        kinds,
        sensor_pos_m: np.ndarray,
        lo: np.ndarray,
        hi: np.ndarray,
        pos_m: np.ndarray,
        payload: np.ndarray,
    ) -> ScanList:
        """The scans whose detections are rows ``lo[s]:hi[s]`` of ``pos_m`` / ``payload``.

        ``kinds``: the sensor kinds' names, or their codes (``KIND_CODES``) as an integer array;
        ``sensor_ids``: a list of the ids, or a function returning it (called when the scans are
        built)."""
        lo, hi = np.asarray(lo, dtype=np.int64), np.asarray(hi, dtype=np.int64)
        lens = hi - lo
        rows = np.repeat(lo - (np.cumsum(lens) - lens), lens) + np.arange(int(lens.sum()))
        return cls.from_flat(t_s, sensor_ids, kinds, sensor_pos_m, lens, pos_m.take(rows, axis=0), payload.take(rows))

    @classmethod
    def from_flat(
        cls,
        t_s: float,
        sensor_ids,
        kinds,
        sensor_pos_m: np.ndarray,
        lens: np.ndarray,
        fpos: np.ndarray,
        fpay: np.ndarray,
    ) -> ScanList:
        """The scans whose detections are, scan after scan, ``lens[s]`` rows of ``fpos`` /
        ``fpay`` (arguments otherwise as ``from_spans``)."""
        lens = np.asarray(lens, dtype=np.int64)
        spos = np.asarray(sensor_pos_m, dtype=np.float64).reshape(-1, 2)
        if isinstance(kinds, np.ndarray) and kinds.dtype.kind in "iu":
            codes = kinds.astype(np.int64)
        else:
            codes = np.array([KIND_CODES.get(k, -1) for k in kinds], dtype=np.int64)

        def make() -> list[Scan]:
            ids = sensor_ids() if callable(sensor_ids) else sensor_ids
            names = [SENSOR_KINDS[c] if 0 <= c < len(SENSOR_KINDS) else kinds[s] for s, c in enumerate(codes.tolist())]
            ends = np.cumsum(lens).tolist()
            return [
                Scan(
                    t_s=t_s,
                    sensor_id=sid,
                    sensor_kind=kind,
                    sensor_pos_m=spos[s],
                    pos_m=fpos[e - n : e],
                    payload=fpay[e - n : e],
                )
                for s, (sid, kind, n, e) in enumerate(zip(ids, names, lens.tolist(), ends))
            ]

        out = cls((), (codes, spos, lens, fpos, fpay))
        out._pending = make
        return out
