"""Cheaper boxing of the arrays that compiled kernels return: a numba extension.

Every kernel of the project (the tracker's, the stack's, the learner's, the framing's and the
world's) returns its arrays to Python through numba's boxing of ``types.Array``. numba 0.60-0.68
builds that call with the Python type of the array (``np.ndarray``, or a subclass) *unpickled on
every call* (``PythonAPI.nrt_adapt_ndarray_to_python``: ``unserialize(serialize_object(
aryty.box_type))``, which goes through ``numba.core.serialize._numba_unpickle``) and never
releases the reference that call returns: each array returned costs ~0.4 us more than it needs
(numba issue #1188, "Returning an array is slow") and adds one to ``np.ndarray``'s refcount. A
tick of a training returns ~120 arrays, a tick of the link ~30 on each side.

``init`` (registered as numba's ``numba_extensions`` entry point ``init`` in ``pyproject.toml``;
numba runs it before it compiles or loads anything) replaces that boxer with one that reads the
type from the compiled function's environment constants, as numba's boxer already does for the
dtype: the same call into numba's runtime (``NRT_adapt_ndarray_to_python_acqref``) with the same
arguments, so the same arrays (``tests/gcs/test_numba_boxing.py``). Measured on machine C: a
kernel returning seven arrays 4.4 -> 1.8 us a call. The boxer is replaced only where numba's is
the code this one was written from (numba 0.60 or later whose source builds the same call); anywhere else numba
is left as it is, and kernels compiled either way give the same results. Kernels already in the
on-disk cache keep the boxing they were compiled with until they are compiled again.
"""

from __future__ import annotations

import inspect

_EXPECTED = ("serialize_object(aryty.box_type)", "[self.voidptr, self.pyobj, intty, intty, self.pyobj]",
             "NRT_adapt_ndarray_to_python_acqref")
installed = False


def _box_array(typ, val, c):
    """numba's ``boxing.box_array`` with the array's Python type an environment constant."""
    from llvmlite import ir
    from numba.core import boxing, cgutils, types
    from numba.np import numpy_support

    if not c.context.enable_nrt:
        return boxing.box_array(typ, val, c)
    dtypeptr = c.env_manager.read_const(c.env_manager.add_const(numpy_support.as_dtype(typ.dtype)))
    pytype = c.env_manager.read_const(c.env_manager.add_const(typ.box_type))
    pyapi, intty = c.pyapi, ir.IntType(32)
    fnty = ir.FunctionType(pyapi.pyobj, [pyapi.voidptr, pyapi.pyobj, intty, intty, pyapi.pyobj])
    fn = pyapi._get_function(fnty, name="NRT_adapt_ndarray_to_python_acqref")
    fn.args[0].add_attribute("captures(none)")
    ndim = c.context.get_constant(types.int32, typ.ndim)
    writable = c.context.get_constant(types.int32, int(typ.mutable))
    aryptr = cgutils.alloca_once_value(c.builder, val)
    out = c.builder.call(fn, [c.builder.bitcast(aryptr, pyapi.voidptr), pytype, ndim, writable, dtypeptr])
    c.context.nrt.decref(c.builder, typ, val)  # the runtime took its reference (steals NRT ref)
    return out


def init() -> None:
    """Install ``_box_array`` as numba's boxer of arrays, if numba's is the one it replaces."""
    global installed
    try:
        import numba
        from numba.core import boxing, pythonapi, types

        major, minor = (int(v) for v in numba.__version__.split(".")[:2])
        src = inspect.getsource(pythonapi.PythonAPI.nrt_adapt_ndarray_to_python)
    except (ImportError, AttributeError, OSError, TypeError, ValueError):
        return
    boxers = pythonapi._boxers.functions
    if not ((major, minor) >= (0, 60) and all(s in src for s in _EXPECTED)
            and boxers.get(types.Array) is boxing.box_array):
        return
    boxers[types.Array] = _box_array
    installed = True
