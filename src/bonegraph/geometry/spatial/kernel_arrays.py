"""geometry/spatial/kernel_arrays.py — the one type contract of the numba kernels' input arrays.

A numba kernel compiles once per distinct argument type, and an array's type holds its dtype,
its layout and whether it is writable (artefact arrays are read-only, arrays made in a step are
not). The Python wrappers pass every input array through ``coords`` (float64) or ``indices``
(int32), C-contiguous and read-only, so a kernel compiles one signature whoever calls it.

The numba types below spell that contract in the kernels' declared signatures (``kernels.kernel``):
an input array is declared read-only (a writable one converts to it), an array a kernel writes
is declared writable.
"""

from __future__ import annotations

import numpy as np
from numba import types

F8, I4, I8, I1, B1 = types.float64, types.int32, types.int64, types.int8, types.boolean


def array_type(dtype, ndim: int, read_only: bool = True) -> types.Array:
    """numba type of a C-contiguous ``ndim``-d array of ``dtype`` (read-only unless a kernel writes it)."""
    return types.Array(dtype, ndim, "C", readonly=read_only)


COORDS = array_type(F8, 2)  # ``coords``: (n, 3) vertices or points, mm
FACES = array_type(I4, 2)   # ``indices``: (m, 3) faces or (k, 2) face pairs
IDS = array_type(I4, 1)     # ``indices``: (k,) face or vertex ids


def _read_only(array: np.ndarray) -> np.ndarray:
    view = array.view()
    view.flags.writeable = False
    return view


def coords(array: np.ndarray) -> np.ndarray:
    """Read-only C-contiguous float64 view of ``array`` (mm; copied only to change dtype or layout)."""
    return _read_only(np.ascontiguousarray(array, dtype=np.float64))


def indices(array: np.ndarray) -> np.ndarray:
    """Read-only C-contiguous int32 view of ``array`` (vertex or face ids; copied only to convert)."""
    return _read_only(np.ascontiguousarray(array, dtype=np.int32))

