"""backends.py — import the compiled geometry libraries the same way everywhere.

Open3D's Linux wheels need the system library ``libusb-1.0`` at import time. When the
machine lacks it, the copy shipped by the ``libusb-package`` wheel (same SONAME) is
loaded globally first, so ``import open3d`` works with no manual step.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
import types


@functools.cache
def open3d() -> types.ModuleType:
    """The ``open3d`` module, with libusb preloaded when the system has none."""
    if ctypes.util.find_library("usb-1.0") is None:
        import libusb_package

        library = libusb_package.get_library_path()
        if library is not None:
            ctypes.CDLL(str(library), mode=ctypes.RTLD_GLOBAL)
    import open3d as o3d

    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
    return o3d


@functools.cache
def pymeshlab() -> types.ModuleType:
    """The ``pymeshlab`` module (imported on first use: it is slow to load)."""
    import pymeshlab as pml

    return pml
