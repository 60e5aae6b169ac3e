"""geometry/spatial/kernels.py — numba kernels declared with the argument types they are called with.

``@kernel(argtypes)`` makes a lazy ``numba.njit(cache=True, nogil=True)`` dispatcher that knows
its one signature (``argtypes``: numba types, ``kernel_arrays``' contract: float64 coordinates,
int32 face and vertex ids). The first call in a process compiles that signature, or loads it
from numba's on-disk cache, and no other: a call with writable instead of read-only arrays runs
the same machine code (numba converts safely), a call that breaks the contract (int64 faces
where int32 are declared) is a ``TypeError`` naming the types, never a silent second compile.

Because the types are declared, a kernel can compile before any data exists: ``compile_ahead``
(run by ``bonegraph.compile_ahead`` in a spare worker process while a run's early nodes work)
writes numba's cache, and the node that calls the kernel later only loads it. A kernel compiles
under a per-kernel file lock (in its numba cache folder), so a process that calls it while
another process compiles it waits for that compile and loads the result instead of compiling it
a second time (the compile-ahead worker skips a kernel a node is compiling).

A kernel found in numba's cache is loaded without numba's compiler set-up: ``Dispatcher.compile``
first refreshes the target context, i.e. imports and installs numba's whole typing and lowering
library (and scipy.linalg, for its BLAS check), ~0.5 s in a fresh process although machine code
loaded from the cache needs only numba's runtime (NRT). Only a compile (a cache miss) pays it.
"""

from __future__ import annotations

import contextlib
import fcntl
import importlib
import os
import threading
import time
from collections.abc import Callable, Iterator

import numba as nb
from numba.core.compiler_lock import global_compiler_lock
from numba.core.runtime import rtsys

_DECLARED: dict[str, dict[str, Kernel]] = {}


class Kernel:
    """A numba dispatcher plus its declared argument types; call it like the function."""

    def __init__(self, function: Callable, argtypes: tuple, options: dict) -> None:
        self.dispatcher = nb.njit(cache=True, nogil=True, **options)(function)
        self.argtypes = tuple(argtypes)
        self.__name__ = function.__name__
        self.__doc__ = function.__doc__
        self._ready = False
        self._lock = threading.Lock()

    def compile_ahead(self, wait: bool = True) -> bool:
        """Compile the declared signature (or load it from numba's cache) into this process.
        With ``wait`` False, a kernel another process is compiling now is skipped (False)."""
        with self._lock:
            if not self._ready and hasattr(self.dispatcher, "disable_compile"):  # not with NUMBA_DISABLE_JIT
                with _compile_lock(self.dispatcher, wait) as locked:
                    if not locked:
                        return False
                    if not self._load_cached():
                        self.dispatcher.compile(self.argtypes)
                # no second signature: numba now converts the arguments safely (a writable array to
                # the declared read-only one) instead of compiling one for their exact types
                self.dispatcher.disable_compile()
            self._ready = True
            return True

    def _load_cached(self) -> bool:
        """Add the declared signature's machine code from numba's on-disk cache to the dispatcher,
        as ``Dispatcher.compile`` does on a cache hit but without its target-context refresh (see
        the module doc; numba's own steps, not its public API: tests/geometry/spatial/test_kernels.py
        checks them on the pinned numba); False when the cache has none for the current source, or
        this numba has no such step (then ``Dispatcher.compile`` loads it, refresh and all)."""
        dispatcher, context = self.dispatcher, self.dispatcher.targetctx
        load = getattr(getattr(dispatcher, "_cache", None), "_load_overload", None)
        if load is None or not hasattr(dispatcher, "_cache_hits"):
            return False
        with global_compiler_lock:
            rtsys.initialize(context)   # the cached code allocates through numba's runtime
            result = load(self.argtypes, context)
            if result is None:
                return False
            dispatcher._cache_hits[self.argtypes] += 1
            context.insert_user_function(result.entry_point, result.fndesc, [result.library])
            dispatcher.add_overload(result)
        return True

    def __call__(self, *args):
        if not self._ready:
            self.compile_ahead()
        return self.dispatcher(*args)


@contextlib.contextmanager
def _compile_lock(dispatcher, wait: bool = True) -> Iterator[bool]:
    """Exclusive lock on ``dispatcher``'s kernel for every process that uses its numba cache
    folder; yields whether it is held (always, when ``wait``). The lock file sits in that folder
    beside numba's own files for the kernel (``broadphase._pairs.lock`` by
    ``broadphase._pairs-170.py311.nbi``): one per kernel and cache, removed with the cache."""
    folder = dispatcher._cache.cache_path
    os.makedirs(folder, exist_ok=True)
    function = dispatcher.py_func
    name = f"{function.__module__.rpartition('.')[2]}.{function.__qualname__}.lock"
    fd = os.open(os.path.join(folder, name), os.O_RDWR | os.O_CREAT, 0o600)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX if wait else fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            yield False
            return
        yield True
    finally:
        os.close(fd)   # closing releases the lock


def kernel(*argtypes, ahead: bool = True, **options) -> Callable[[Callable], Kernel]:
    """Decorator: ``function`` as a ``Kernel`` for ``argtypes`` (numba types, one per argument).

    ``ahead=False`` declares a kernel that only a rarely taken branch calls: ``compile_ahead``
    (which reads this declaration from the source) leaves it to compile at its first call.
    ``options`` go to ``numba.njit``."""

    def wrap(function: Callable) -> Kernel:
        declared = Kernel(function, argtypes, options)
        _DECLARED.setdefault(function.__module__, {})[function.__name__] = declared
        return declared

    return wrap


def declared_kernel(module: str, name: str) -> Kernel:
    """The ``Kernel`` ``name`` of module ``module`` (imported here: a ``bonegraph`` module, as
    ``compile_ahead`` finds them in the source; any other name is refused, never imported)."""
    if module.split(".")[0] != "bonegraph":
        raise ValueError(f"{module}: kernels live in bonegraph modules only")
    importlib.import_module(module)
    return _DECLARED[module][name]


def compile_ahead(module: str, name: str, wait: bool = True) -> float | None:
    """Compile (or load from numba's cache) kernel ``module.name``; the seconds it took, or None
    when ``wait`` is False and another process is compiling it now."""
    started = time.perf_counter()
    done = declared_kernel(module, name).compile_ahead(wait)
    return time.perf_counter() - started if done else None
