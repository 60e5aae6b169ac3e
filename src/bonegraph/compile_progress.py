"""compile_progress.py — says on the console which numba kernel compiles, and for how long.

The kernels (``@njit(cache=True)`` in ``bonegraph.geometry``) compile on their first call in a
fresh environment and load from numba's on-disk cache afterwards. ``install`` is numba's
extension hook (entry point ``numba_extensions: init`` in pyproject.toml): numba calls it in
every process before that process compiles anything, so a process that never uses a kernel
never imports numba for it. It registers a ``numba:compile`` event listener that reports the
outermost compile of each bonegraph kernel (callees compile inside it) as two lines:
``compiling numba kernel tri_tri._test_pairs (first run only) ...`` and ``compiled ... in 2.1 s``.

Lines go to ``report``: stderr by default; a run points it at its progress display
(``reporting``), and pool workers send theirs to the parent through a queue (``executors``).
"""

from __future__ import annotations

import contextlib
import sys
import time
from collections.abc import Callable, Iterator

PACKAGE = "bonegraph"


def _to_stderr(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


_report: Callable[[str], None] = _to_stderr


def emit(line: str) -> None:
    """Send one line to the current reporter."""
    _report(line)


def set_report(report: Callable[[str], None]) -> Callable[[str], None]:
    """Make ``report`` receive the compile lines of this process; returns the previous one."""
    global _report
    previous, _report = _report, report
    return previous


@contextlib.contextmanager
def reporting(report: Callable[[str], None]) -> Iterator[None]:
    """Compile lines of this process go to ``report`` inside the block."""
    previous = set_report(report)
    try:
        yield
    finally:
        set_report(previous)


def kernel_name(dispatcher) -> str:
    """``module.function`` of a numba dispatcher, e.g. ``tri_tri._test_pairs``."""
    function = dispatcher.py_func
    return f"{function.__module__.rpartition('.')[2]}.{function.__qualname__}"


def install() -> None:
    """Register the compile listener (numba's ``numba_extensions`` init hook; once per process)."""
    from numba.core import event

    class CompileListener(event.Listener):
        """Reports the outermost compile of a bonegraph kernel (compiles hold numba's global lock,
        so one depth counter serves every thread)."""

        depth = 0
        started = 0.0

        def on_start(self, ev) -> None:
            self.depth += 1
            if self.depth == 1:
                self.started = time.perf_counter()
                dispatcher = ev.data["dispatcher"]
                self.outermost = dispatcher.py_func.__module__.startswith(PACKAGE)
                if self.outermost:
                    emit(f"  compiling numba kernel {kernel_name(dispatcher)} (first run only) ...")

        def on_end(self, ev) -> None:
            self.depth -= 1
            if self.depth == 0 and self.outermost:
                seconds = time.perf_counter() - self.started
                emit(f"  compiled  {kernel_name(ev.data['dispatcher'])} in {seconds:.1f} s")

    event.register("numba:compile", CompileListener())
