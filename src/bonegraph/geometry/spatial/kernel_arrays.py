"""geometry/spatial/kernel_arrays.py — the one type contract of the numba kernels' input arrays.

A numba kernel compiles once per distinct argument type, and an array's type holds its dtype,
its layout and whether it is writable (artefact arrays are read-only, arrays made in a step are
not). The Python wrappers pass every input array through ``coords`` (float64) or ``indices``
(int32), C-contiguous and read-only, so a kernel compiles one signature whoever calls it.
"""

from __future__ import annotations

import numpy as np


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
