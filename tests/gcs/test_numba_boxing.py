"""The numba extension of ``gcs.numba_boxing``: arrays returned by compiled functions are the
arrays numba's own boxing gives, without its per-call unpickling of their type (and its leak of
a reference to ``np.ndarray`` per array)."""

from __future__ import annotations

import inspect
import sys

import numba
import numpy as np
import pytest
from numba.core import boxing, pythonapi, types

from gcs import numba_boxing


def _numba_builds_the_expected_call() -> bool:
    src = inspect.getsource(pythonapi.PythonAPI.nrt_adapt_ndarray_to_python)
    return all(s in src for s in numba_boxing._EXPECTED)


def _compiled():
    """Fresh (uncached) compiled functions."""

    @numba.njit
    def same(a):
        return a

    @numba.njit
    def several(n):
        a = np.arange(n, dtype=np.float64)
        b = np.zeros((n, 3), dtype=np.int16)
        b[:, 1] = 7
        return a, b, a[::2], b.T, np.ones(0, dtype=np.bool_), a.reshape(1, n)

    return same, several


ARGS = [(np.arange(12.0).reshape(3, 4),), (np.arange(12.0).reshape(3, 4).T,), (np.arange(12.0).reshape(3, 4)[:, ::2],),
        (np.frombuffer(b"abcdefgh", dtype=np.uint8),), (np.zeros(0),)]


@pytest.fixture(scope="module")
def kernels():
    """The same functions compiled with the extension's boxer and with numba's own."""
    numba.njit(lambda: 0)()  # numba runs its extensions' init before its first compilation
    ours = _compiled()
    for n in (0, 1, 5):
        ours[1](n)
    for a in ARGS:
        ours[0](*a)
    boxers = pythonapi._boxers.functions
    mine = boxers[types.Array]
    boxers[types.Array] = boxing.box_array
    try:
        stock = _compiled()
        for n in (0, 1, 5):
            stock[1](n)
        for a in ARGS:
            stock[0](*a)
    finally:
        boxers[types.Array] = mine
    return ours, stock


def _same_array(got, want):
    assert type(got) is type(want) and got.dtype == want.dtype and got.shape == want.shape
    assert got.strides == want.strides and got.flags.writeable == want.flags.writeable
    assert got.flags.c_contiguous == want.flags.c_contiguous and got.flags.owndata == want.flags.owndata
    assert np.array_equal(got, want)


def test_the_extension_is_registered_where_numba_builds_the_call_it_replaces(kernels):
    from importlib import metadata

    eps = [e for e in metadata.entry_points().select(group="numba_extensions") if e.value == "gcs.numba_boxing:init"]
    assert eps, "pyproject.toml's numba_extensions entry point is not installed"
    if not _numba_builds_the_expected_call():
        pytest.skip(f"numba {numba.__version__} builds another call: its own boxer is kept")
    assert numba_boxing.installed
    assert pythonapi._boxers.functions[types.Array] is numba_boxing._box_array
    assert pythonapi._boxers.functions[types.Array] is not boxing.box_array


@pytest.mark.parametrize("n", [0, 1, 5])
def test_returned_arrays_are_those_of_numbas_own_boxing(kernels, n):
    (same, several), (same0, several0) = kernels
    got, want = several(n), several0(n)
    for g, w in zip(got, want):
        _same_array(g, w)
    got[0][:] = -1.0  # each new array owns its memory: writing one leaves the others
    assert not (got[1] == -1).any()
    for a in ARGS:  # an argument returned: a view of it, as numba's
        y, y0 = same(*a), same0(*a)
        _same_array(y, y0)
        assert np.shares_memory(y, a[0]) == np.shares_memory(y0, a[0])


def test_returning_arrays_keeps_the_refcount_of_their_type(kernels):
    """numba's boxer took a reference to ``np.ndarray`` per array returned and never gave it back."""
    if not numba_boxing.installed:
        pytest.skip("numba's own boxer is in use")
    (_, several), _ = kernels
    several(3)
    before = sys.getrefcount(np.ndarray)
    for _ in range(1000):
        several(3)
    assert sys.getrefcount(np.ndarray) - before < 10
