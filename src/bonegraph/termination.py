"""termination.py — SIGTERM as an exception, so a stopped run ends its workers and writes nothing half-way.

The CLI calls ``raise_on_sigterm``: a SIGTERM then raises ``Terminated`` in the main thread,
the scheduler kills its pool workers (``PoolExecutor.terminate``), the batch closes its Dask
cluster, and the CLI exits with ``EXIT_CODE`` (128 + SIGTERM, as a shell reports it). Cache
commits are atomic on their own; a block that must not stop half-way (moving a run's output
files into the out dir) runs ``uninterrupted``: a SIGTERM arriving inside is raised when it ends.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator

EXIT_CODE = 128 + signal.SIGTERM


class Terminated(BaseException):
    """The process was asked to stop (SIGTERM): like ``KeyboardInterrupt``, no node's error."""


class _Held:
    depth = 0           # nesting of ``uninterrupted`` blocks in the main thread
    pending = False     # a SIGTERM arrived inside one


def raise_on_sigterm() -> None:
    """From now on a SIGTERM raises ``Terminated`` in the main thread (call from the main thread)."""
    signal.signal(signal.SIGTERM, _on_sigterm)


def _on_sigterm(signum, frame) -> None:
    if _Held.depth:
        _Held.pending = True
        return
    raise Terminated("terminated by SIGTERM")


@contextlib.contextmanager
def uninterrupted() -> Iterator[None]:
    """Run the block to its end even if SIGTERM arrives; raise ``Terminated`` after it then.

    Signals interrupt only the main thread, so in any other thread this does nothing.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    _Held.depth += 1
    try:
        yield
    finally:
        _Held.depth -= 1
        if not _Held.depth and _Held.pending:
            _Held.pending = False
            raise Terminated("terminated by SIGTERM")
