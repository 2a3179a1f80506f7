"""The check that the world's compiled loops were written for the fields their NamedTuples have.

The loops take their NamedTuple arguments as plain tuples and name them back (``Allies(*allies)``),
and return plain tuples in their results' field order: the field order is part of the compiled
code. numba's cache keys on a loop's own source file alone, so each file of this package holds
the ``layout`` its loops were written for, and checks it at import: a changed field fails loudly
(and changing the constant recompiles the file's loops) instead of running stale code.
"""

from __future__ import annotations

import zlib


def layout(types: tuple) -> int:
    """A CRC-32 of NamedTuple classes: their names and fields, in order."""
    return zlib.crc32(repr([(t.__name__, t._fields) for t in types]).encode())


def check(module: str, types: tuple, expected: int) -> None:
    """Raise ImportError unless ``types`` have the ``expected`` layout."""
    got = layout(types)
    if got != expected:
        raise ImportError(
            f"{module}: the fields of its NamedTuples changed (layout {got:#010x}, its loops were written "
            f"for {expected:#010x}): check the loops against them, then set LAYOUT there (numba's cache "
            "keys on a loop's own file)"
        )
